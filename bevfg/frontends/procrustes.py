"""Weighted rigid 2-D alignment in numpy: closed-form Procrustes, its covariance, and RANSAC.

Convention, the one of the torch solver :mod:`network.procrustes`: the points ``p`` of frame i
come first, their matches ``q`` in frame j second, then the weights. :func:`weighted_procrustes`
minimises ``sum_n w_n |p_n - T_ij q_n|^2`` (equivalently ``sum_n w_n |q_n - T_ji p_n|^2``, the
form the torch solver writes) with the weights entering once, linearly; its result names both
directions: ``T_ij`` (pose of frame j seen from frame i, what the front ends report, solved in
closed form) and ``T_ji`` (its inverse, what the torch solver returns). The covariance, as the
torch one, is that of ``T_ij`` under the model ``p_n = T_ij q_n + e_n``, in the local tangent
order (x, y, theta). With weighted centroids and centred points P, Q the optimal yaw of T_ij is

    theta_ij = atan2(sum_n w_n (Q_n x P_n), sum_n w_n (Q_n . P_n)),

a proper rotation by construction (no reflection case when solving for the angle directly), and
``t_ij = p_bar - R(theta_ij) q_bar``. Degenerate input (fewer than two points, weights ≈ 0,
coincident points) gives the identity with ``ok`` False, never NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bevfg.geometry import se2, se2_inverse

__all__ = [
    "UNINFORMATIVE_COV",
    "Procrustes2D",
    "ProcrustesCovariance",
    "RansacResult",
    "procrustes_covariance",
    "ransac_procrustes",
    "weighted_procrustes",
]

#: Covariance given with failed or ill-conditioned solves: effectively "no information" (m², m², rad²).
UNINFORMATIVE_COV = np.diag([1e4, 1e4, 1e2])


@dataclass(frozen=True)
class Procrustes2D:
    """Result of :func:`weighted_procrustes`.

    Attributes:
        T_ij: (3, 3) SE(2), ``p ≈ T_ij q`` (pose of frame j seen from frame i).
        ok: False for degenerate input (weights ~ 0, fewer than 2 distinct points).
        cost: weighted sum of squared residuals, ``sum_n w_n |p_n - T_ij q_n|²``.
    """

    T_ij: np.ndarray
    ok: bool
    cost: float

    @property
    def T_ji(self) -> np.ndarray:
        """(3, 3) the inverse, ``q ≈ T_ji p`` (the direction :func:`network.procrustes.weighted_procrustes` returns)."""
        return se2_inverse(self.T_ij)


_DEGENERATE = Procrustes2D(np.eye(3), False, float("inf"))


def weighted_procrustes(p: np.ndarray, q: np.ndarray, w: np.ndarray | None = None) -> Procrustes2D:
    """Closed-form minimiser of ``sum_n w_n |p_n - T_ij q_n|²`` over SE(2) (see the module docstring).

    Args:
        p: (N, 2) points of frame i, metres. q: (N, 2) their matches in frame j, metres.
        w: (N,) non-negative weights (None = ones); non-finite points or weights count as weight 0.
    Returns:
        :class:`Procrustes2D`; degenerate input gives the identity with ok=False (no NaN).
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    if p.shape != q.shape:
        raise ValueError(f"p and q must have the same shape, got {p.shape} and {q.shape}")
    w = np.ones(len(p)) if w is None else np.asarray(w, dtype=np.float64).reshape(-1)
    if len(w) != len(p):
        raise ValueError(f"{len(w)} weights for {len(p)} points")
    finite = np.isfinite(w) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(p), axis=1)
    w = np.where(finite & (w > 0), w, 0.0)
    q = np.where(finite[:, None], q, 0.0)
    p = np.where(finite[:, None], p, 0.0)
    W = float(w.sum())
    if len(p) < 2 or W <= 1e-12:
        return _DEGENERATE
    q_bar = w @ q / W  # (2,)
    p_bar = w @ p / W
    Q, P = q - q_bar, p - p_bar  # (N, 2) centred
    cross = float(np.sum(w * (Q[:, 0] * P[:, 1] - Q[:, 1] * P[:, 0])))
    dot = float(np.sum(w * (Q[:, 0] * P[:, 0] + Q[:, 1] * P[:, 1])))
    spread = float(np.sum(w * np.sum(Q**2, axis=1)))
    if spread <= 1e-12 * W or np.hypot(cross, dot) <= 1e-15:
        return _DEGENERATE
    theta = np.arctan2(cross, dot)
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s], [s, c]])
    t = p_bar - R @ q_bar
    r = p - q @ R.T - t  # (N, 2) residuals in frame i
    return Procrustes2D(se2(t[0], t[1], theta), True, float(np.sum(w * np.sum(r**2, axis=1))))


class ProcrustesCovariance(NamedTuple):
    """Result of :func:`procrustes_covariance`: cov (3, 3), the variance factor s2 used, and the
    condition number of the Hessian (``UNINFORMATIVE_COV`` stands in above 1e12)."""

    cov: np.ndarray
    s2: float
    cond: float


def procrustes_covariance(
    p: np.ndarray, q: np.ndarray, w: np.ndarray, T_ij: np.ndarray, s2_floor: float = 1.0
) -> ProcrustesCovariance:
    """Gauss-Newton covariance (3, 3) of ``T_ij`` in ``p ≈ T_ij q``, local (x, y, theta) order.

    Residuals ``r_n = p_n - T_ij exp(ξ) q_n`` have Jacobian ``-R [I₂ | J q_n]`` in the right
    (local, GTSAM) perturbation ξ = (x, y, theta), J the 90° rotation; hence
    ``JᵀWJ = sum_n w_n [[I₂, J q_n], [(J q_n)ᵀ, |q_n|²]]`` (the Hessian of
    :func:`network.procrustes.procrustes_covariance`). With weights ``w_n = 1/σ_n²`` the variance
    factor is ``s² = max(sum w r² / (2N - 3), s2_floor)`` and ``Σ = s² (JᵀWJ)⁻¹``.

    Args:
        p: (N, 2) frame-i points; q: (N, 2) their matches in frame j (inliers), N >= 2, metres.
        w: (N,) weights, 1/m².
        T_ij: (3, 3) SE(2) solution.
        s2_floor: lower bound of the variance factor (1 = never more confident than the
            assumed per-point noise).
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    R, t = T_ij[:2, :2], T_ij[:2, 2]
    r = p - q @ R.T - t
    Jq = np.stack([-q[:, 1], q[:, 0]], axis=1)  # J @ q, (N, 2)
    H = np.zeros((3, 3))
    H[0, 0] = H[1, 1] = w.sum()
    H[:2, 2] = H[2, :2] = w @ Jq
    H[2, 2] = float(w @ np.sum(q**2, axis=1))
    dof = max(2 * len(q) - 3, 1)
    s2 = max(float(np.sum(w * np.sum(r**2, axis=1))) / dof, s2_floor)
    cond = float(np.linalg.cond(H))
    if not np.isfinite(cond) or cond > 1e12:
        return ProcrustesCovariance(UNINFORMATIVE_COV.copy(), s2, cond)
    cov = s2 * np.linalg.inv(H)
    return ProcrustesCovariance(0.5 * (cov + cov.T), s2, cond)


@dataclass(frozen=True)
class RansacResult:
    """Robust 2-D rigid alignment (:func:`ransac_procrustes`).

    Attributes:
        T_ij: (3, 3) SE(2), ``p ≈ T_ij q`` refined on the inliers.
        inliers: (N,) bool.
        ok: False when no hypothesis reached ``min_inliers``.
        iterations: hypotheses drawn.
    """

    T_ij: np.ndarray
    inliers: np.ndarray
    ok: bool
    iterations: int


def ransac_procrustes(
    p: np.ndarray,
    q: np.ndarray,
    var: np.ndarray,
    *,
    thresh_sigma: float = 3.0,
    max_iters: int = 500,
    confidence: float = 0.999,
    min_inliers: int = 10,
    refine_iters: int = 3,
    rng: np.random.Generator | None = None,
) -> RansacResult:
    """Weighted Procrustes inside RANSAC: ``p ≈ T_ij q`` with per-match variances.

    Minimal samples of 2 matches; a match is an inlier when its residual is within
    ``thresh_sigma`` of its own standard deviation (``|r_n|² < thresh_sigma² var_n``);
    the best consensus is refined by weighted Procrustes (w = 1/var) and re-scored
    ``refine_iters`` times. The iteration count adapts to the inlier ratio.

    Args:
        p: (N, 2) frame-i points; q: (N, 2) their matches in frame j, metres.
        var: (N,) residual variance of each match, m² (weights are 1/var).
        rng: random generator (default: seeded 0, so results are reproducible).
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    var = np.asarray(var, dtype=np.float64).reshape(-1)
    n = len(p)
    if n < max(2, min_inliers):
        return RansacResult(np.eye(3), np.zeros(n, dtype=bool), False, 0)
    rng = np.random.default_rng(0) if rng is None else rng
    w = 1.0 / var
    thr2 = thresh_sigma**2 * var

    def score(T):
        d2 = np.sum((p - q @ T[:2, :2].T - T[:2, 2]) ** 2, axis=1)
        # MSAC-style truncated cost: ties between equal inlier counts go to the tighter fit.
        return d2 < thr2, float(np.sum(np.minimum(d2, thr2) * w))

    best_inl, best_cost, iters, needed = None, np.inf, 0, max_iters
    while iters < min(needed, max_iters):
        iters += 1
        a, b = rng.choice(n, size=2, replace=False)
        if np.sum((q[a] - q[b]) ** 2) < 1e-4:
            continue
        fit = weighted_procrustes(p[[a, b]], q[[a, b]])
        if not fit.ok:
            continue
        inl, cost = score(fit.T_ij)
        if cost < best_cost:
            best_inl, best_cost = inl, cost
            ratio = max(inl.mean(), 1e-3)
            needed = int(np.ceil(np.log(1 - confidence) / np.log(max(1 - ratio**2, 1e-12))))
    if best_inl is None or best_inl.sum() < min_inliers:
        return RansacResult(np.eye(3), np.zeros(n, dtype=bool) if best_inl is None else best_inl, False, iters)
    return _refine_consensus(p, q, w, best_inl, score, min_inliers, refine_iters, iters)


def _refine_consensus(p, q, w, inl, score, min_inliers: int, refine_iters: int, iters: int) -> RansacResult:
    """RANSAC's last stage: weighted Procrustes on the inliers, re-scored, until they stop changing."""
    T = np.eye(3)
    for _ in range(max(refine_iters, 1)):
        fit = weighted_procrustes(p[inl], q[inl], w[inl])
        if not fit.ok:
            return RansacResult(np.eye(3), inl, False, iters)
        T = fit.T_ij
        new_inl, _ = score(T)
        if new_inl.sum() < min_inliers:
            break
        if np.array_equal(new_inl, inl):
            break
        inl = new_inl
    return RansacResult(T, inl, bool(inl.sum() >= min_inliers), iters)
