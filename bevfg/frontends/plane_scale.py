"""Metric scale of a two-view motion from the road: the plane-induced homography with known R, t.

A calibrated pair gives the camera motion ``X_j = R X_i + s t`` up to the scale s (``|t| = 1``).
Points of the ground plane ``nᵀ X_i = h`` (n: the plane's unit normal in camera i, pointing
down; h: the camera's height over it) move by the homography ``R + t mᵀ`` with ``m = (s / h) n``:
their rays obey ``x_j ~ R x_i + t (mᵀ x_i)``, linear in m. :func:`fit_road_motion` screens the
tracked road features with a free homography in RANSAC, solves m linearly with R and t fixed,
then refines R, t and m together by Gauss-Newton on the road points' transfer residuals, the
other epipolar inliers' Sampson distances and a Gaussian prior on the plane's tilt (a plane
tilted more than ``max_tilt`` from the prior normal is refused). It returns ``s = h |m|``, the
refined motion, the fitted normal (the camera's pitch and roll over the road in this pair) and
the covariance of (rotation, direction, scale) from the fit (``σ² (JᵀJ)⁻¹``, each residual
group weighted by its own variance). Working in the image rather than on triangulated points
keeps the small-baseline pairs honest: a road point that barely moves has a small Jacobian
instead of a wild depth.

Coordinates are normalised (``K⁻¹`` applied); residuals are in pixels through the focal length
``f``. numpy, and OpenCV for the homography's RANSAC.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from bevfg.frontends.two_view import perturbed, sampson_px

__all__ = ["PlaneFit", "fit_road_motion", "ground_normal", "homography_residuals"]


@dataclass(frozen=True)
class PlaneFit:
    """A ground plane fitted to one pair.

    Attributes:
        scale: metres of camera translation, ``h |m|``.
        R: (3, 3), t: (3,) unit: the motion refined jointly with the plane.
        cov: (6, 6) covariance of (ω, t angles, scale) (see :func:`bevfg.frontends.two_view.perturbed`).
        normal: (3,) fitted unit normal in camera i (pointing down).
        tilt_deg: angle between the fitted and the calibrated normal, degrees.
        inliers: (N,) bool over the candidate points.
        rms_px: residual RMS of the inliers, pixels.
    """

    scale: float
    R: np.ndarray
    t: np.ndarray
    cov: np.ndarray
    normal: np.ndarray
    tilt_deg: float
    inliers: np.ndarray
    rms_px: float
    diagnostics: dict[str, float] = field(default_factory=dict)

    @property
    def sigma(self) -> float:
        """Standard deviation of ``scale``, metres."""
        return float(np.sqrt(max(self.cov[5, 5], 0.0)))


def ground_normal(T_body_cam: np.ndarray) -> tuple[np.ndarray, float]:
    """The body's ground plane z = 0 in the camera frame: unit normal n (3,) pointing down and height h.

    With ``X_b = R_bc X_c + p_bc``, the plane ``e3ᵀ X_b = 0`` is ``nᵀ X_c = h`` for
    ``n = -R_bcᵀ e3`` and ``h = p_bc[2]`` (the camera's height over the ground).
    """
    T = np.asarray(T_body_cam, dtype=np.float64)
    return -T[2, :3].copy(), float(T[2, 3])


def _rays(x: np.ndarray) -> np.ndarray:
    return np.c_[np.asarray(x, dtype=np.float64).reshape(-1, 2), np.ones(len(x))]


def homography_residuals(m: np.ndarray, x_i: np.ndarray, x_j: np.ndarray, R: np.ndarray, t: np.ndarray, f: float):
    """Image residuals (..., N, 2) in pixels of ``x_j`` against ``x_i`` moved by ``R + t mᵀ``.

    Args:
        m: (3,) or (H, 3) plane vectors (H hypotheses); x_i, x_j: (N, 2) normalised coordinates.
        R: (3, 3), t: (3,) the pair's motion; f: focal length, pixels.
    Points whose prediction falls behind camera j get a residual of 1e6.
    """
    r = _rays(x_i)
    q = (r @ R.T)[None] + np.einsum("k,hn->hnk", t, np.atleast_2d(m) @ r.T)  # (H, N, 3)
    z = q[..., 2]
    bad = z <= 1e-9
    pred = q[..., :2] / np.where(bad, 1.0, z)[..., None]
    res = f * (pred - np.asarray(x_j, dtype=np.float64)[None])
    res[bad] = 1e6
    return res if np.ndim(m) == 2 else res[0]


def _linear_rows(x_i, x_j, R, t):
    """The cross-product equations (N, 2, 3) A m = b (N, 2) of each point."""
    r = _rays(x_i)
    Rr = r @ R.T
    a, b = x_j[:, 0], x_j[:, 1]
    A = np.stack([(t[0] - a * t[2])[:, None] * r, (t[1] - b * t[2])[:, None] * r], axis=1)
    rhs = np.stack([a * Rr[:, 2] - Rr[:, 0], b * Rr[:, 2] - Rr[:, 1]], axis=1)
    return A, rhs


def _tilt_deg(m: np.ndarray, n0: np.ndarray) -> np.ndarray:
    m = np.atleast_2d(m)
    c = (m @ n0) / np.maximum(np.linalg.norm(m, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _joint_residuals(p, R0, t0, m0, road, epi, f, n0, tilt_sigma):
    """Residuals of the 8 parameters p = (ω, t angles, δm): road homography (2Nr), epipolar (Ne), tilt prior (3)."""
    R, t = perturbed(R0, t0, p[:5])
    m = m0 + p[5:]
    r_road = homography_residuals(m, road[0], road[1], R, t, f).reshape(-1)
    r_epi = sampson_px(R, t, epi[0], epi[1], f)
    tilt = (m - (m @ n0) * n0) / (max(float(np.linalg.norm(m)), 1e-12) * tilt_sigma)
    return r_road, r_epi, tilt


def _joint_solve(R, t, m, road, epi, f, n0, tilt_sigma, sigma_floor_px, iters=4):
    """Gauss-Newton of (R, t, m) on road and epipolar residuals, each group weighted by its own variance.

    Returns (R, t, m, C) with C the (8, 8) covariance of (ω, t angles, δm) at the solution.
    """
    eps = np.array([1e-6] * 5 + [1e-6 * max(float(np.linalg.norm(m)), 1e-6)] * 3)
    for it in range(iters + 1):
        rr, re, rt = _joint_residuals(np.zeros(8), R, t, m, road, epi, f, n0, tilt_sigma)
        s_road = max(float(np.sqrt(rr @ rr / max(len(rr) - 3, 1))), sigma_floor_px)
        s_epi = max(float(np.sqrt(re @ re / max(len(re) - 5, 1))), sigma_floor_px) if len(re) else 1.0
        w = np.r_[np.full(len(rr), 1 / s_road), np.full(len(re), 1 / s_epi), np.ones(len(rt))]
        r0 = np.r_[rr, re, rt] * w
        J = np.empty((len(r0), 8))
        for k in range(8):
            d = np.zeros(8)
            d[k] = eps[k]
            J[:, k] = (
                (
                    np.r_[_joint_residuals(d, R, t, m, road, epi, f, n0, tilt_sigma)]
                    - np.r_[_joint_residuals(-d, R, t, m, road, epi, f, n0, tilt_sigma)]
                )
                * w
                / (2 * eps[k])
            )
        info = J.T @ J
        if it == iters:
            return R, t, m, np.linalg.pinv(info, rcond=1e-12)
        step = -np.linalg.lstsq(J, r0, rcond=None)[0]
        R, t = perturbed(R, t, step[:5])
        m = m + step[5:]
    raise AssertionError("unreachable")


def fit_road_motion(
    road: tuple[np.ndarray, np.ndarray],
    epi: tuple[np.ndarray, np.ndarray],
    R: np.ndarray,
    t: np.ndarray,
    f: float,
    n0: np.ndarray,
    h: float,
    thresh_px: float = 1.0,
    max_tilt_deg: float = 8.0,
    tilt_sigma_deg: float = 2.0,
    sigma_floor_px: float = 0.3,
    min_inliers: int = 15,
) -> PlaneFit | None:
    """The road plane of a pair, the metric scale it gives and the motion refined with it; None when it fails.

    Args:
        road: normalised coordinates (N, 2) in frames i and j of the candidate road points.
        epi: (M, 2) pairs of the other epipolar inliers (they refine R and t).
        R: (3, 3), t: (3,) the unit-translation motion ``X_j = R X_i + s t`` (from the essential matrix).
        f: focal length in pixels (residuals and ``thresh_px`` in pixels).
        n0: (3,) the calibrated ground normal in camera i (pointing down); h: camera height, metres.
        max_tilt_deg: a plane tilted further from n0 is rejected; tilt_sigma_deg: the tilt prior's sigma.
        sigma_floor_px: lower bound of the residual sigmas used for the covariance.
        min_inliers: fewer road inliers gives None.
    """
    x_i, x_j = (np.asarray(a, dtype=np.float64).reshape(-1, 2) for a in road)
    t = np.asarray(t, dtype=np.float64).reshape(3) / max(float(np.linalg.norm(t)), 1e-12)
    if len(x_i) < max(min_inliers, 8):
        return None
    try:  # the road's inliers: a free homography absorbs the essential matrix's rotation error
        H, mask = cv2.findHomography(x_i * f, x_j * f, cv2.RANSAC, 1.5 * thresh_px, maxIters=500, confidence=0.999)
    except cv2.error:
        return None
    if H is None or mask is None or mask.sum() < min_inliers:
        return None
    inl = mask.ravel() > 0
    A, rhs = _linear_rows(x_i[inl], x_j[inl], R, t)
    m = np.linalg.lstsq(A.reshape(-1, 3), rhs.reshape(-1), rcond=None)[0]
    tilt_sigma = np.radians(tilt_sigma_deg)
    for _ in range(2):  # solve, re-classify the road points, solve again if they changed
        if m @ n0 <= 0 or _tilt_deg(m, n0)[0] > 2 * max_tilt_deg:
            return None
        R, t, m, C = _joint_solve(R, t, m, (x_i[inl], x_j[inl]), epi, f, n0, tilt_sigma, sigma_floor_px)
        new = np.linalg.norm(homography_residuals(m, x_i, x_j, R, t, f), axis=-1) < thresh_px
        if new.sum() < min_inliers or np.array_equal(new, inl):
            break
        inl = new
    tilt = float(_tilt_deg(m, n0)[0])
    if m @ n0 <= 0 or tilt > max_tilt_deg or inl.sum() < min_inliers:
        return None
    res = homography_residuals(m, x_i[inl], x_j[inl], R, t, f)
    norm_m = float(np.linalg.norm(m))
    G = np.zeros((6, 8))
    G[:5, :5] = np.eye(5)
    G[5, 5:] = h * m / norm_m
    diag = {"plane_inliers": float(inl.sum()), "plane_candidates": float(len(x_i))}
    rms = float(np.sqrt(np.mean(res**2)))
    return PlaneFit(h * norm_m, R, t, G @ C @ G.T, m / norm_m, tilt, inl, rms, diag)
