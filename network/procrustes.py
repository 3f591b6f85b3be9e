"""Differentiable weighted 2-D Procrustes and its covariance (paper Sec. III-D; covariance: docs/network.md).

:func:`weighted_procrustes` solves ``min_{R, t} sum_n w_n |q_n - (R p_n + t)|^2`` over
proper rotations, for points ``p`` of frame i and their matches ``q`` in frame j, i.e.
it returns ``T_ji`` (the model turns that into ``T_ij`` in one place). The weights
enter once, linearly (not squared). In 2-D the optimal proper rotation has a closed form
equivalent to the SVD of the weighted cross-covariance with the reflection fix
``diag(1, det(V U^T))``: with centred points P, Q,

    cos(theta) ∝ C = sum_n w_n (P_n . Q_n),   sin(theta) ∝ S = sum_n w_n (P_n x Q_n),

so ``R = [[C, -S], [S, C]] / sqrt(C^2 + S^2)``, which is a rotation by construction
(a mirrored configuration gets the best *proper* rotation, never a reflection). This
form also exports to ONNX (no SVD, no atan2).

Degenerate input (weights ≈ 0, fewer than two effective points, collinear or
coincident points, C = S = 0) never raises or produces NaN/inf: the result stays finite
(uniform weights stand in for all-zero ones, R = I where the rotation is undefined) and
``ok`` is False.

:func:`procrustes_covariance` gives the 3x3 covariance of ``T_ij`` in GTSAM's local
tangent order (x, y, theta): the Gauss-Newton Hessian of the weighted alignment cost at
the solution, scaled by the residual variance estimated with an effective sample size.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = [
    "DEGENERATE_STD",
    "ProcrustesResult",
    "inverse_3x3",
    "pitch_aware_translation",
    "procrustes_covariance",
    "weighted_procrustes",
]

#: Std (x m, y m, theta rad) reported for a flagged (degenerate) solve.
DEGENERATE_STD = (10.0, 10.0, 1.0)

_EPS_W = 1e-9  # total weight below which the weights count as all zero
_REL_COLLINEAR = 1e-6  # smallest/largest eigenvalue of the weighted point spread below which points are collinear


class ProcrustesResult(NamedTuple):
    """Solution of ``q ≈ R p + t``.

    Attributes:
        R: (B, 2, 2) proper rotation. t: (B, 2) translation, metres.
        ok: (B,) False for degenerate input (see module docstring).
        n_eff: (B,) effective number of points ``(sum w)^2 / sum w^2``.
    """

    R: torch.Tensor
    t: torch.Tensor
    ok: torch.Tensor
    n_eff: torch.Tensor


def _normalised_weights(w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights summing to one (uniform where they are all ≈ 0) and the 'has weight' flag."""
    w = w.clamp_min(0.0)
    total = w.sum(dim=-1, keepdim=True)  # (B, 1)
    has = total > _EPS_W
    uniform = torch.full_like(w, 1.0 / w.shape[-1])
    return torch.where(has, w / torch.where(has, total, torch.ones_like(total)), uniform), has[:, 0]


def weighted_procrustes(
    p: torch.Tensor, q: torch.Tensor, w: torch.Tensor, R_fixed: torch.Tensor | None = None
) -> ProcrustesResult:
    """Weighted rigid 2-D alignment ``q ≈ R p + t`` (returns T_ji for p in i, q in j).

    Args:
        p: (B, N, 2) source points, metres. q: (B, N, 2) target points, metres.
        w: (B, N) non-negative weights (used linearly, once).
        R_fixed: optional (B, 2, 2) rotation to use instead of the solved one (the
            translation is then the weighted optimum for that rotation: GCT).
    """
    if p.shape != q.shape or p.shape[-1] != 2 or w.shape != p.shape[:-1]:
        raise ValueError(
            f"expected p, q (B, N, 2) and w (B, N), got {tuple(p.shape)}, {tuple(q.shape)}, {tuple(w.shape)}"
        )
    wn, has = _normalised_weights(w)  # (B, N)
    p_bar = (wn.unsqueeze(-1) * p).sum(dim=1)  # (B, 2)
    q_bar = (wn.unsqueeze(-1) * q).sum(dim=1)
    P = p - p_bar.unsqueeze(1)  # (B, N, 2)
    Q = q - q_bar.unsqueeze(1)
    C = (wn * (P[..., 0] * Q[..., 0] + P[..., 1] * Q[..., 1])).sum(dim=1)  # (B,)
    S = (wn * (P[..., 0] * Q[..., 1] - P[..., 1] * Q[..., 0])).sum(dim=1)

    # Spread of the source points (2x2 weighted covariance) and of the targets.
    a = (wn * P[..., 0] ** 2).sum(dim=1)
    b = (wn * P[..., 0] * P[..., 1]).sum(dim=1)
    d = (wn * P[..., 1] ** 2).sum(dim=1)
    half_tr = 0.5 * (a + d)
    disc = torch.sqrt(0.25 * (a - d) ** 2 + b**2 + 1e-30)
    lam_min, lam_max = half_tr - disc, half_tr + disc
    spread_q = (wn * (Q**2).sum(-1)).sum(dim=1)
    scale = half_tr + 0.5 * spread_q  # (B,) m^2, sets the size below which C, S count as zero

    r2 = C**2 + S**2
    rot_ok = r2 > (1e-12 * scale) ** 2 + 1e-30
    r = torch.sqrt(torch.where(rot_ok, r2, torch.ones_like(r2)))
    c = torch.where(rot_ok, C / r, torch.ones_like(C))
    s = torch.where(rot_ok, S / r, torch.zeros_like(S))
    R = torch.stack([torch.stack([c, -s], dim=-1), torch.stack([s, c], dim=-1)], dim=-2)  # (B, 2, 2)
    if R_fixed is not None:
        R = R_fixed.to(p.dtype)
    t = q_bar - (R @ p_bar.unsqueeze(-1)).squeeze(-1)

    n_eff = 1.0 / (wn**2).sum(dim=1)
    not_collinear = lam_min > _REL_COLLINEAR * lam_max + 1e-12
    ok = has & rot_ok & not_collinear & (n_eff >= 2.0)
    return ProcrustesResult(R=R, t=t, ok=ok, n_eff=n_eff)


def pitch_aware_translation(
    p: torch.Tensor, q: torch.Tensor, w: torch.Tensor, R: torch.Tensor, height: float, ridge: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Translation of ``q ≈ R p + t + δ [g(q_x), 0]`` with the rotation R held: t and the relative pitch δ.

    A ground point ``x`` ahead of a camera ``height`` up is seen at the depression angle
    ``atan(h / x)``; a pitch change δ of frame j moves it to ``h / tan(atan(h / x) + δ) ≈ x − g(x) δ``,
    ``g(x) = (x² + h²) / h`` (small angles): a forward shift that grows with the distance, where a
    translation shifts every point alike — so a spread of keypoint distances separates the two.
    Minimises ``Σ w r² + ridge · δ²`` (weights normalised to sum one; ``ridge`` in m² per rad²,
    > 0 keeps the 2x2 system regular); the sideways component is Procrustes' own.

    Args:
        p, q: (B, N, 2) points of frames i and j, metres. w: (B, N) non-negative weights.
        R: (B, 2, 2) the rotation of T_ji (from :func:`weighted_procrustes`).
    Returns:
        t: (B, 2) translation of T_ji; delta: (B,) the fitted relative pitch, radians (its sign
        is that of the shift ``g(x) δ``).
    """
    if ridge <= 0:
        raise ValueError(f"ridge must be > 0, got {ridge}")
    wn, _ = _normalised_weights(w)  # (B, N)
    Rp = p @ R.transpose(1, 2)  # (B, N, 2)
    r = q - Rp
    g = (q[..., 0] ** 2 + height**2) / height  # (B, N)
    s_g, s_gg = (wn * g).sum(1), (wn * g * g).sum(1) + ridge
    s_r, s_rg = (wn * r[..., 0]).sum(1), (wn * r[..., 0] * g).sum(1)
    det = s_gg - s_g**2  # weights sum to one; > 0 by Cauchy-Schwarz and the ridge
    tx = (s_gg * s_r - s_g * s_rg) / det
    delta = (s_rg - s_g * s_r) / det
    ty = (wn * r[..., 1]).sum(1)
    return torch.stack([tx, ty], dim=-1), delta


def inverse_3x3(M: torch.Tensor) -> torch.Tensor:
    """Inverse of (B, 3, 3) matrices by the adjugate (exports to ONNX, unlike linalg.inv)."""
    a, b, c = M[:, 0, 0], M[:, 0, 1], M[:, 0, 2]
    d, e, f = M[:, 1, 0], M[:, 1, 1], M[:, 1, 2]
    g, h, i = M[:, 2, 0], M[:, 2, 1], M[:, 2, 2]
    A, B_, C = e * i - f * h, -(d * i - f * g), d * h - e * g
    D, E, F = -(b * i - c * h), a * i - c * g, -(a * h - b * g)
    G, H, I = b * f - c * e, -(a * f - c * d), a * e - b * d
    det = a * A + b * B_ + c * C
    adj = torch.stack([torch.stack([A, D, G], -1), torch.stack([B_, E, H], -1), torch.stack([C, F, I], -1)], -2)
    return adj / det.view(-1, 1, 1)


def procrustes_covariance(
    p: torch.Tensor,
    q: torch.Tensor,
    w: torch.Tensor,
    T_ij: torch.Tensor,
    ok: torch.Tensor | None = None,
    floor_xy: float = 0.0,
    floor_theta: float = 0.0,
    scale: float = 1.0,
) -> torch.Tensor:
    """Covariance (B, 3, 3) of ``T_ij`` in the local tangent order (x, y, theta).

    Model: ``p_n = T_ij q_n + e_n`` with isotropic per-axis noise of variance
    ``sigma^2 / w_n``. Perturbing the estimate on the right, ``T_ij exp(xi)``, the
    Gauss-Newton Hessian of ``sum w_n |p_n - T_ij exp(xi) q_n|^2`` at xi = 0 is

        H = sum_n w_n [[1, 0, -q_ny], [0, 1, q_nx], [-q_ny, q_nx, |q_n|^2]]

    and ``sigma^2 = sum w_n |e_n|^2 / (2 n_eff - 3)`` with the effective sample size
    ``n_eff = (sum w)^2 / sum w^2`` (= the usual 2N - 3 degrees of freedom for equal
    weights). Result: ``scale * sigma^2 H^-1 + diag(floor_xy^2, floor_xy^2, floor_theta^2)``;
    rows flagged not ``ok`` get ``diag(DEGENERATE_STD)^2``. Invariant to the scale of w.

    Args:
        p: (B, N, 2) frame-i points; q: (B, N, 2) frame-j points (metres).
        w: (B, N) weights. T_ij: (B, 3, 3) the estimate. ok: (B,) validity flags.
    """
    wn, _ = _normalised_weights(w)  # (B, N), sums to one
    R, t = T_ij[:, :2, :2], T_ij[:, :2, 2]
    e = p - (q @ R.transpose(1, 2) + t.unsqueeze(1))  # (B, N, 2) residuals in frame i
    chi2 = (wn * (e**2).sum(-1)).sum(dim=1)  # (B,) weighted mean squared residual
    n_eff = 1.0 / (wn**2).sum(dim=1)
    dof = torch.clamp(2.0 * n_eff - 3.0, min=1.0)
    qx, qy = q[..., 0], q[..., 1]
    one = torch.ones_like(qx)
    zero = torch.zeros_like(qx)
    J_rows = torch.stack(
        [
            torch.stack([one, zero, -qy], -1),
            torch.stack([zero, one, qx], -1),
            torch.stack([-qy, qx, qx**2 + qy**2], -1),
        ],
        dim=-2,
    )  # (B, N, 3, 3)
    H = (wn.unsqueeze(-1).unsqueeze(-1) * J_rows).sum(dim=1)  # (B, 3, 3)
    eye = torch.eye(3, dtype=p.dtype, device=p.device).expand_as(H)
    trace = H.diagonal(dim1=-2, dim2=-1).sum(-1).view(-1, 1, 1)
    H = H + 1e-9 * (trace + 1.0) * eye  # keeps the inverse finite for collinear/coincident points
    cov = scale * (chi2 / dof).view(-1, 1, 1) * inverse_3x3(H)
    cov = 0.5 * (cov + cov.transpose(1, 2))
    floor = torch.tensor([floor_xy**2, floor_xy**2, floor_theta**2], dtype=p.dtype, device=p.device)
    cov = cov + eye * floor  # (diag_embed has no ONNX export; eye * row vector is diagonal)
    if ok is not None:
        bad = torch.tensor([s**2 for s in DEGENERATE_STD], dtype=p.dtype, device=p.device)
        cov = torch.where(ok.view(-1, 1, 1), cov, eye * bad)
    return cov
