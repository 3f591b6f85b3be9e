"""Pose loss (METHOD.md §2.7).

``L = |tx - tx*| + |ty - ty*| + alpha * |wrap(theta - theta*)|``, averaged over the batch,
alpha = 10 (paper). We use the paper's written form (an angle difference) rather than
the reference implementation's ``alpha * L1(R_hat^T R*, I)``: it is in radians, has the
same minimum, and its gradient does not vanish for large rotation errors. The wrapped
difference is ``atan2(sin d, cos d)`` of ``d = theta - theta*`` so it lies in (-pi, pi].
"""

from __future__ import annotations

import torch

__all__ = ["pose_loss", "se2_theta"]


def se2_theta(T: torch.Tensor) -> torch.Tensor:
    """Heading (B,) in radians of SE(2) matrices (B, 3, 3)."""
    return torch.atan2(T[:, 1, 0], T[:, 0, 0])


def pose_loss(
    T_pred: torch.Tensor, T_gt: torch.Tensor, alpha: float = 10.0
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """L1 pose loss between predicted and ground-truth ``T_ij``.

    Args:
        T_pred: (B, 3, 3) predicted SE(2) poses; T_gt: (B, 3, 3) ground truth.
        alpha: weight of the angle term, metres per radian.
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
    et = torch.atan2(torch.sin(d), torch.cos(d)).abs()
    loss = (ex + ey + alpha * et).mean()
    return loss, {"tx": ex.mean().detach(), "ty": ey.mean().detach(), "theta": et.mean().detach()}
