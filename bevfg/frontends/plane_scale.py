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

from bevfg.frontends.two_view import perturbed, sampson_jacobian, sampson_px, tangent_basis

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
    """(N, 3) rays (x, y, 1) of normalised coordinates (N, 2)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 2)
    r = np.ones((len(x), 3))
    r[:, :2] = x
    return r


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


def _road_jacobian(R, t, m, x_i, x_j, f):
    """Road transfer residuals (2N,) and their Jacobian (2N, 8) in (ω, t angles, δm) at p = 0.

    ``q = R r + t (mᵀ r)`` moves by ``-[R r]x`` per unit ω, by ``b_k (mᵀ r)`` per t angle and by
    ``t rᵀ`` per δm; the pixel ``f q[:2] / q[2]`` by the projection's derivative. Points behind
    camera j keep the residual 1e6 of :func:`homography_residuals` and a zero Jacobian.
    """
    r = _rays(x_i)
    Rr = r @ R.T
    mr = r @ m
    q = Rr + mr[:, None] * t
    z = q[:, 2]
    bad = z <= 1e-9
    zs = np.where(bad, 1.0, z)
    dq = np.empty((len(r), 3, 8))
    dq[:, :, :3] = 0.0  # e_k × R r: column k of -[R r]x
    dq[:, 1, 0], dq[:, 2, 0] = -Rr[:, 2], Rr[:, 1]
    dq[:, 0, 1], dq[:, 2, 1] = Rr[:, 2], -Rr[:, 0]
    dq[:, 0, 2], dq[:, 1, 2] = -Rr[:, 1], Rr[:, 0]
    B = tangent_basis(t)
    dq[:, :, 3] = mr[:, None] * B[0]
    dq[:, :, 4] = mr[:, None] * B[1]
    dq[:, :, 5:] = t[None, :, None] * r[:, None, :]
    pred = q[:, :2] / zs[:, None]
    J = f * (dq[:, :2] - pred[:, :, None] * dq[:, 2:3]) / zs[:, None, None]  # (N, 2, 8)
    res = f * (pred - x_j)
    res[bad] = 1e6
    J[bad] = 0.0
    return res.reshape(-1), J.reshape(-1, 8)


def _tilt_jacobian(m, n0, tilt_sigma):
    """Tilt prior residuals (3,) ``P m / (|m| σ)`` (P: projection off n0) and their Jacobian (3, 8)."""
    P = np.eye(3) - np.outer(n0, n0)
    nm = max(float(np.linalg.norm(m)), 1e-12)
    J = np.zeros((3, 8))
    J[:, 5:] = (P / nm - np.outer(P @ m, m) / nm**3) / tilt_sigma
    return P @ m / (nm * tilt_sigma), J


def _joint_system(R, t, m, road, epi, f, n0, tilt_sigma, sigma_floor_px):
    """Weighted residuals (K,) and Jacobian (K, 8) of the joint fit, each group by its own residual sigma."""
    rr, Jr = _road_jacobian(R, t, m, road[0], road[1], f)
    re, Je = sampson_jacobian(R, t, epi[0], epi[1], f)
    rt, Jt = _tilt_jacobian(m, n0, tilt_sigma)
    s_road = max(float(np.sqrt(rr @ rr / max(len(rr) - 3, 1))), sigma_floor_px)
    s_epi = max(float(np.sqrt(re @ re / max(len(re) - 5, 1))), sigma_floor_px) if len(re) else 1.0
    nr, ne = len(rr), len(re)
    J = np.zeros((nr + ne + 3, 8))
    J[:nr] = Jr / s_road
    J[nr : nr + ne, :5] = Je / s_epi
    J[nr + ne :] = Jt
    return np.concatenate([rr / s_road, re / s_epi, rt]), J


def _joint_solve(R, t, m, road, epi, f, n0, tilt_sigma, sigma_floor_px, iters=4):
    """Gauss-Newton of (R, t, m) on road and epipolar residuals, each group weighted by its own variance.

    Analytic Jacobians (:func:`_road_jacobian`, :func:`bevfg.frontends.two_view.sampson_jacobian`,
    :func:`_tilt_jacobian`); stops early once a step moves no parameter by more than 1e-7 (relative
    for m). Returns (R, t, m, C) with C the (8, 8) covariance of (ω, t angles, δm)
    at the solution.
    """
    epi = (np.asarray(epi[0], dtype=np.float64).reshape(-1, 2), np.asarray(epi[1], dtype=np.float64).reshape(-1, 2))
    for it in range(iters + 1):
        r0, J = _joint_system(R, t, m, road, epi, f, n0, tilt_sigma, sigma_floor_px)
        if it == iters:
            return R, t, m, np.linalg.pinv(J.T @ J, rcond=1e-12)
        step = -np.linalg.lstsq(J, r0, rcond=None)[0]
        R, t = perturbed(R, t, step[:5])
        m = m + step[5:]
        if np.abs(step[:5]).max() < 1e-7 and np.abs(step[5:]).max() < 1e-7 * np.linalg.norm(m):
            return R, t, m, np.linalg.pinv(J.T @ J, rcond=1e-12)  # converged: J is the solution's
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
    if H is None or mask is None:
        return None
    inl = mask.ravel() > 0
    if inl.sum() < min_inliers:
        return None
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
