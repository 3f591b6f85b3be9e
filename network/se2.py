"""SE(2) on batched torch tensors: the network's twin of :mod:`bevfg.geometry` (numpy).

Conventions are :mod:`bevfg.geometry`'s (docs/conventions.md): a pose is a 3x3 homogeneous matrix,
``T_ab`` maps points of frame b into frame a, ``T_ij = inv(T_wi) @ T_wj`` is the pose of j
seen from i, and tangent vectors are ordered ``(x, y, theta)`` (metres, radians).

Every function takes a batch with a leading dimension B and keeps its input's dtype and
device. The matrix builders use no SVD, ``linalg.inv`` or atan2, so they export to ONNX; the
angle read-outs (:func:`se2_theta`, :func:`se2_xyt`, :func:`wrap_angle`) use atan2 and serve
the training losses.

Angles from atan2 lie in (-pi, pi]; :func:`bevfg.geometry.wrap_angle` wraps to [-pi, pi)
(the two differ only at exactly ±pi).
"""

from __future__ import annotations

import torch

__all__ = ["se2_from_xyt", "se2_inverse", "se2_matrix", "se2_theta", "se2_xyt", "wrap_angle"]


def se2_matrix(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """SE(2) matrices (B, 3, 3) from rotations R (B, 2, 2) and translations t (B, 2), metres."""
    B = R.shape[0]
    top = torch.cat([R, t.unsqueeze(-1)], dim=-1)  # (B, 2, 3)
    bottom = torch.tensor([0.0, 0.0, 1.0], dtype=R.dtype, device=R.device).expand(B, 1, 3)
    return torch.cat([top, bottom], dim=1)


def se2_from_xyt(xi: torch.Tensor) -> torch.Tensor:
    """SE(2) matrices (B, 3, 3) from ``(x, y, theta)`` vectors xi (B, 3) (components, not the exponential map)."""
    c, s = torch.cos(xi[:, 2]), torch.sin(xi[:, 2])  # (B,)
    R = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # (B, 2, 2)
    return se2_matrix(R, xi[:, :2])


def se2_inverse(T: torch.Tensor) -> torch.Tensor:
    """Inverse (B, 3, 3) of SE(2) matrices T (B, 3, 3), via R^T: ``T_ji`` from ``T_ij``."""
    R_t = T[:, :2, :2].transpose(1, 2)  # (B, 2, 2)
    return se2_matrix(R_t, -(R_t @ T[:, :2, 2:]).squeeze(-1))


def se2_theta(T: torch.Tensor) -> torch.Tensor:
    """Heading (B,) in radians, in (-pi, pi], of SE(2) matrices T (B, 3, 3)."""
    return torch.atan2(T[:, 1, 0], T[:, 0, 0])


def se2_xyt(T: torch.Tensor) -> torch.Tensor:
    """``(x, y, theta)`` vectors (B, 3) of SE(2) matrices T (B, 3, 3); theta as :func:`se2_theta`."""
    return torch.stack([T[:, 0, 2], T[:, 1, 2], se2_theta(T)], dim=1)


def wrap_angle(theta: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to (-pi, pi] as ``atan2(sin, cos)`` (differentiable everywhere). Shape preserved."""
    return torch.atan2(torch.sin(theta), torch.cos(theta))
