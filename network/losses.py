"""Pose loss (paper Sec. III-E) and the optional match, depth and attitude supervision.

``L = |tx - tx*| + |ty - ty*| + alpha * |wrap(theta - theta*)|``, averaged over the batch,
alpha = 10 (paper). We use the paper's written form (an angle difference) rather than
the reference implementation's ``alpha * L1(R_hat^T R*, I)``: it is in radians, has the
same minimum, and its gradient does not vanish for large rotation errors. The wrapped
difference is ``atan2(sin d, cos d)`` of ``d = theta - theta*`` so it lies in (-pi, pi].
"""

from __future__ import annotations

import numpy as np
import torch

from network.config import NetworkConfig
from network.keypoints import sample_bilinear
from network.se2 import se2_theta, wrap_angle

__all__ = ["attitude_loss", "depth_bin_targets", "depth_ce", "match_ce", "match_loss", "pose_loss"]


def pose_loss(
    T_pred: torch.Tensor, T_gt: torch.Tensor, alpha: float = 10.0, weight: torch.Tensor | None = None
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """L1 pose loss between predicted and ground-truth ``T_ij``.

    Args:
        T_pred: (B, 3, 3) predicted SE(2) poses; T_gt: (B, 3, 3) ground truth (or pseudo-labels).
        alpha: weight of the angle term, metres per radian.
        weight: (B,) non-negative per-pair weights (a pseudo-label's confidence), or None (all 1):
            the loss and its parts are then the weighted means ``sum(w l) / sum(w)``.
    Returns:
        ``(loss, parts)``: scalar loss; parts has detached batch means ``tx``, ``ty`` (m)
        and ``theta`` (rad) of the absolute errors.
    """
    if T_pred.shape != T_gt.shape or T_pred.shape[-2:] != (3, 3):
        raise ValueError(f"expected two (B, 3, 3) tensors, got {tuple(T_pred.shape)} and {tuple(T_gt.shape)}")
    T_gt = T_gt.to(T_pred.dtype)
    ex = (T_pred[:, 0, 2] - T_gt[:, 0, 2]).abs()
    ey = (T_pred[:, 1, 2] - T_gt[:, 1, 2]).abs()
    d = se2_theta(T_pred) - se2_theta(T_gt)
    et = wrap_angle(d).abs()
    if weight is None:
        mean = torch.mean
    else:
        if weight.shape != ex.shape:
            raise ValueError(f"weight must be (B,) = {tuple(ex.shape)}, got {tuple(weight.shape)}")
        w = weight.to(ex.dtype)
        mean = lambda e: (w * e).sum() / w.sum().clamp(min=1e-12)  # noqa: E731
    loss = mean(ex + ey + alpha * et)
    return loss, {"tx": mean(ex).detach(), "ty": mean(ey).detach(), "theta": mean(et).detach()}


# ----------------------------------------------------------------------------- match supervision


def _true_matches(est, T_gt: torch.Tensor, net_cfg: NetworkConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the true motion puts each keypoint of frame i in frame j (B, N, 2), and which count (B, N).

    ``est.kpts_i``: (B, N, 2) keypoints of frame i, metres; ``T_gt``: (B, 3, 3) true ``T_ij``.
    """
    kp_i = est.kpts_i.float()
    R_ij, t_ij = T_gt[:, :2, :2], T_gt[:, :2, 2]
    q_true = torch.einsum("bji,bnj->bni", R_ij, kp_i - t_ij[:, None, :])  # R_ij^T (p - t_ij) = T_ji p
    c = net_cfg.cell
    lo = torch.tensor([net_cfg.x_min + c, net_cfg.y_min + c], device=kp_i.device)
    hi = torch.tensor([net_cfg.x_max - c, net_cfg.y_max - c], device=kp_i.device)
    inside = ((q_true > lo) & (q_true < hi)).all(-1)
    inside &= ((q_true - kp_i).abs() < net_cfg.window_m - c).all(-1)
    return q_true.detach(), inside


def match_ce(est, T_gt: torch.Tensor, model) -> torch.Tensor:
    """Mean -log p(true match) over the keypoints whose true match is in the grid and window.

    ``est``: a :class:`network.model.PoseEstimate` with ``kpts_i`` (B, N, 2) and ``prob``
    (B, N, rows * cols); ``T_gt``: (B, 3, 3) true ``T_ij``; ``model``: its ``cfg`` and ``grid``.
    """
    cfg = model.cfg
    q_true, inside = _true_matches(est, T_gt, cfg)
    B, N, _ = est.prob.shape
    prob_maps = est.prob.float().reshape(B * N, 1, cfg.bev_rows, cfg.bev_cols)
    p = sample_bilinear(prob_maps, q_true.reshape(B * N, 1, 2), model.grid).reshape(B, N)
    ce = -torch.log(p.clamp(min=1e-12))
    return (ce * inside).sum() / inside.sum().clamp(min=1)


def match_loss(est, T_gt: torch.Tensor, net_cfg: NetworkConfig) -> torch.Tensor:
    """Mean Huber distance (m) between soft matches and the true positions of the keypoints.

    The true match of keypoint p (frame i, body metres) is ``T_ji p``; keypoints whose true
    match leaves the grid or the search window are not counted. ``est``: a
    :class:`network.model.PoseEstimate` with ``kpts_i``, ``kpts_j`` (B, N, 2); ``T_gt``: (B, 3, 3).
    """
    q_true, inside = _true_matches(est, T_gt, net_cfg)
    c = net_cfg.cell
    err = (est.kpts_j.float() - q_true).norm(dim=-1)
    huber = torch.where(err < c, 0.5 * err**2 / c, err - 0.5 * c)
    return (huber * inside).sum() / inside.sum().clamp(min=1)


# ----------------------------------------------------------------------------- depth supervision


def depth_bin_targets(depth: np.ndarray, depth_values: np.ndarray, feature_size: tuple[int, int]) -> np.ndarray:
    """Depth-bin class of every frustum cell from a metric depth map (BEVDepth-style targets).

    Args:
        depth: (H, W) depth along the camera z axis, metres; NaN or <= 0 where unknown (sky,
            no LiDAR return). H and W must be whole multiples of the feature map's size.
        depth_values: (D,) increasing depth-bin centres, metres (``NetworkConfig.depth_values()``).
        feature_size: (Hf, Wf) of the frustum feature map.
    Returns:
        (Hf, Wf) int64: the bin nearest to the median known depth of the cell's pixel block,
        -1 where fewer than half of the block's pixels have a depth or the median lies
        beyond half a bin outside the bins' range.
    """
    depth = np.asarray(depth, dtype=np.float64)
    Hf, Wf = feature_size
    H, W = depth.shape
    if H % Hf or W % Wf:
        raise ValueError(f"depth map {W}x{H} is not a whole multiple of the feature map {Wf}x{Hf}")
    bh, bw = H // Hf, W // Wf
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
    blocks = d.reshape(Hf, bh, Wf, bw).transpose(0, 2, 1, 3).reshape(Hf, Wf, bh * bw)
    known = np.isfinite(blocks).sum(-1)
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(known[..., None] > 0, blocks, 0.0), axis=-1)
    dv = np.asarray(depth_values, dtype=np.float64)
    idx = np.abs(med[..., None] - dv).argmin(-1)
    half_lo, half_hi = (dv[1] - dv[0]) / 2, (dv[-1] - dv[-2]) / 2
    ok = (2 * known >= bh * bw) & (med >= dv[0] - half_lo) & (med <= dv[-1] + half_hi)
    return np.where(ok, idx, -1).astype(np.int64)


def depth_ce(depth_prob: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean ``-log p(true depth bin)`` over the frustum cells that have a target.

    Args:
        depth_prob: (B, D, Hf, Wf) depth probabilities (the lift's softmax).
        target: (B, Hf, Wf) int64 bin classes, -1 = no target (:func:`depth_bin_targets`).
    Returns:
        Scalar; 0 (with a gradient path) when no cell has a target.
    """
    if depth_prob.ndim != 4 or target.shape != (depth_prob.shape[0], *depth_prob.shape[2:]):
        raise ValueError(f"depth_prob (B, D, Hf, Wf) and target (B, Hf, Wf) disagree: "
                         f"{tuple(depth_prob.shape)}, {tuple(target.shape)}")  # fmt: skip
    valid = target >= 0
    prob = depth_prob.to(torch.promote_types(depth_prob.dtype, torch.float32))
    p = prob.gather(1, target.clamp(min=0).unsqueeze(1))[:, 0]  # (B, Hf, Wf)
    ce = -torch.log(p.clamp(min=1e-12))
    return (ce * valid).sum() / valid.sum().clamp(min=1)


def attitude_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Smooth-L1 (beta 0.1 deg) of predicted against true body (pitch, roll), both (B, 2) radians, in degrees."""
    if pred.shape != target.shape:
        raise ValueError(f"attitude shapes differ: {tuple(pred.shape)} vs {tuple(target.shape)}")
    return torch.nn.functional.smooth_l1_loss(torch.rad2deg(pred), torch.rad2deg(target), beta=0.1)
