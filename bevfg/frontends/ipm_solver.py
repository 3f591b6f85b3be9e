"""The ``ipm`` front ends' robust solve: T_ij and a camera pitch offset from matched BEV pixels.

Matched BEV pixels of frames i and j are put on the ground of the prior geometry, a rigid
motion is fitted by weighted Procrustes in RANSAC (:mod:`bevfg.frontends.procrustes`, frame-i
points first: ``p_i ≈ T_ij q_j``), each match weighted by 1/σ² from its BEV and image
localisation noise; with ``refine_pitch`` a pitch offset δ shared by both frames is then found
by a bounded 1-D search (each δ re-projects the inliers' image pixels onto the ground and solves
the Procrustes in closed form, plus a Gaussian prior on δ), alternating with re-classifying the
inliers. The covariance is the Gauss-Newton one, ``s² (JᵀWJ)⁻¹`` with δ marginalised.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bevfg.frontends.ground import BevGrid, ground_homography, ground_point_variance, image_to_ground, transform_h
from bevfg.frontends.procrustes import (
    UNINFORMATIVE_COV,
    ProcrustesCovariance,
    procrustes_covariance,
    ransac_procrustes,
    weighted_procrustes,
)
from bevfg.geometry import pitched, se2_exp
from bevfg.types import Camera, MatchFailure

__all__ = ["GroundSolution", "GroundSolver", "PitchFit"]


@dataclass(frozen=True)
class PitchFit:
    """A rigid fit of the inliers, jointly with the camera pitch offset when refined."""

    T: np.ndarray  # (3, 3) T_ij
    delta: float  # pitch offset, rad
    inliers: np.ndarray  # (M,) bool over the matches
    cost: float  # whitened cost on the inliers (with the pitch prior)


@dataclass(frozen=True)
class GroundSolution:
    """What :meth:`GroundSolver.solve` found: the fit and its covariance, or why there is none."""

    fit: PitchFit | None  # None when the solve failed (``failure`` says why)
    cov: np.ndarray | None  # (3, 3) covariance of T_ij, before the floor
    failure: MatchFailure | None
    diagnostics: dict[str, float]


@dataclass(frozen=True)
class GroundSolver:
    """Robust pitch-aware T_ij of matched BEV pixels (parameters as :class:`bevfg.frontends.ipm.IpmFrontEnd`'s).

    Attributes:
        camera: the mounted camera; grid: the BEV raster the pixels are in.
        sigma_img_px, sigma_bev_px: localisation noise of a feature in the image and the BEV, pixels.
        thresh_sigma: RANSAC inlier threshold in standard deviations of each match.
        min_inliers: fewer inliers fail the solve.
        refine_pitch: refine the pitch offset jointly with T_ij.
        pitch0: the prior pitch offset, rad; pitch_sigma its prior std, rad; max_pitch its bound, rad.
        s2_floor: lower bound of the residual variance factor.
    """

    camera: Camera
    grid: BevGrid
    sigma_img_px: float
    sigma_bev_px: float
    thresh_sigma: float
    min_inliers: int
    refine_pitch: bool
    pitch0: float
    pitch_sigma: float
    max_pitch: float
    s2_floor: float
    H_img_ground: np.ndarray = field(init=False, repr=False)  # (3, 3) at the prior pitch
    H_img_bev: np.ndarray = field(init=False, repr=False)  # (3, 3) BEV pixels -> image pixels

    def __post_init__(self):
        # The BEV is warped with the prior pitch; refinement works on the image pixels.
        object.__setattr__(self, "H_img_ground", ground_homography(self.camera_at(self.pitch0)))
        object.__setattr__(self, "H_img_bev", self.H_img_ground @ self.grid.A_body_px)

    def camera_at(self, delta: float) -> Camera:
        """The camera pitched by ``delta`` rad (absolute offset) from its mounting."""
        T = pitched(self.camera.T_body_cam, delta)
        return Camera(np.asarray(self.camera.K, dtype=np.float64), T, self.camera.width, self.camera.height)

    def _ground(self, pix: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
        """Image pixels (N, 2) -> ground points (N, 2) for pitch offset ``delta`` (absolute), valid mask."""
        return image_to_ground(ground_homography(self.camera_at(delta)), pix)

    def _fit_inliers(self, pix_i, pix_j, var, inliers, delta0) -> PitchFit:
        """Weighted Procrustes on ``inliers``, jointly with the pitch offset when refining."""
        w = 1.0 / var

        def solve(delta):
            p, vp = self._ground(pix_i, delta)
            q, vq = self._ground(pix_j, delta)
            sel = inliers & vp & vq
            fit = weighted_procrustes(p[sel], q[sel], w[sel])
            prior = ((delta - self.pitch0) / self.pitch_sigma) ** 2 if self.refine_pitch else 0.0
            return fit, fit.cost + prior

        if self.refine_pitch:
            from scipy.optimize import minimize_scalar

            lo, hi = self.pitch0 - self.max_pitch, self.pitch0 + self.max_pitch
            opt = minimize_scalar(lambda d: solve(d)[1], bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
            delta = float(opt.x)
        else:
            delta = float(delta0)
        fit, cost = solve(delta)
        return PitchFit(fit.T_ij if fit.ok else np.eye(3), delta, inliers, cost if fit.ok else float("inf"))

    def _classify(self, pix_i, pix_j, var, T, delta) -> np.ndarray:
        p, vp = self._ground(pix_i, delta)
        q, vq = self._ground(pix_j, delta)
        r = p - q @ T[:2, :2].T - T[:2, 2]
        return vp & vq & (np.sum(r**2, axis=1) < self.thresh_sigma**2 * var)

    def _covariance(self, pix_i, pix_j, var, fit: PitchFit) -> ProcrustesCovariance:
        """Gauss-Newton covariance of T_ij (3, 3), marginalising the pitch offset when refined."""
        sel = fit.inliers
        if not self.refine_pitch:
            p, _ = self._ground(pix_i[sel], fit.delta)
            q, _ = self._ground(pix_j[sel], fit.delta)
            return procrustes_covariance(p, q, 1.0 / var[sel], fit.T, self.s2_floor)
        sw = 1.0 / np.sqrt(var[sel])

        def resid(x):  # (2N,) whitened residuals at T exp(xi), pitch delta + d
            p, _ = self._ground(pix_i[sel], fit.delta + x[3])
            q, _ = self._ground(pix_j[sel], fit.delta + x[3])
            T = fit.T @ se2_exp(x[:3])
            return ((p - q @ T[:2, :2].T - T[:2, 2]) * sw[:, None]).ravel()

        r0 = resid(np.zeros(4))
        eps = np.array([1e-5, 1e-5, 1e-6, 1e-6])
        J = np.empty((len(r0), 4))
        for a in range(4):
            e = np.zeros(4)
            e[a] = eps[a]
            J[:, a] = (resid(e) - resid(-e)) / (2 * eps[a])
        H = J.T @ J
        H[3, 3] += 1.0 / self.pitch_sigma**2
        dof = max(len(r0) - 4, 1)
        s2 = max(float(r0 @ r0) / dof, self.s2_floor)
        cond = float(np.linalg.cond(H))
        if not np.isfinite(cond) or cond > 1e14:
            return ProcrustesCovariance(UNINFORMATIVE_COV.copy(), s2, cond)
        cov = s2 * np.linalg.inv(H)[:3, :3]
        return ProcrustesCovariance(0.5 * (cov + cov.T), s2, cond)

    def solve(self, uv_i: np.ndarray, uv_j: np.ndarray, rng: np.random.Generator) -> GroundSolution:
        """Robust T_ij from matched BEV pixels of frames i and j (M, 2): RANSAC on the prior
        geometry, then alternating pitch refinement and inlier re-classification."""
        diag: dict[str, float] = {}
        pix_i = transform_h(self.H_img_bev, uv_i)
        pix_j = transform_h(self.H_img_bev, uv_j)
        p_i, q_j = self.grid.to_body(uv_i), self.grid.to_body(uv_j)
        var = (
            2 * (self.sigma_bev_px * self.grid.res) ** 2
            + ground_point_variance(self.H_img_ground, p_i, self.sigma_img_px)
            + ground_point_variance(self.H_img_ground, q_j, self.sigma_img_px)
        )
        # The first pass tolerates the prior pitch's distortion with a wider threshold.
        wide = 2.0 if self.refine_pitch else 1.0
        rs = ransac_procrustes(
            p_i, q_j, var, thresh_sigma=wide * self.thresh_sigma, min_inliers=self.min_inliers, rng=rng
        )
        diag["ransac_iters"] = float(rs.iterations)
        if not rs.ok:
            diag["n_inliers"] = float(rs.inliers.sum())
            return GroundSolution(None, None, MatchFailure.TOO_FEW_INLIERS, diag)
        fit = PitchFit(rs.T_ij, self.pitch0, rs.inliers, float("inf"))
        for _ in range(3 if self.refine_pitch else 1):
            fit = self._fit_inliers(pix_i, pix_j, var, fit.inliers, fit.delta)
            inl = self._classify(pix_i, pix_j, var, fit.T, fit.delta)
            if inl.sum() < self.min_inliers:
                break
            if np.array_equal(inl, fit.inliers):
                break
            fit = PitchFit(fit.T, fit.delta, inl, fit.cost)
        else:
            fit = self._fit_inliers(pix_i, pix_j, var, fit.inliers, fit.delta)
        diag["n_inliers"] = float(fit.inliers.sum())
        diag["pitch_offset_deg"] = float(np.degrees(fit.delta))
        if fit.inliers.sum() < self.min_inliers or not np.isfinite(fit.cost):
            return GroundSolution(None, None, MatchFailure.TOO_FEW_INLIERS, diag)
        cov, s2, cond = self._covariance(pix_i, pix_j, var, fit)
        diag.update({"s2": s2, "hessian_cond": cond})
        if cond > 1e14:
            return GroundSolution(None, None, MatchFailure.DEGENERATE, diag)
        return GroundSolution(fit, cov, None, diag)
