"""The paper's "BEV + CNNs + MLPs" baseline head: regress T_ij from two BEV maps.

The same image encoder, lift and UNet as BEV-DWPVO produce each frame's BEV
descriptors; instead of keypoints, soft matching and weighted Procrustes, the two
descriptor maps are concatenated and a strided CNN followed by an MLP regresses the
relative pose ``(x, y, theta)`` of frame j seen from frame i (so no inversion is needed)
and a per-axis log-variance. This is the paper's central ablation (Table "BEV + CNNs +
MLPs" vs keypoints + Procrustes): what the explicit geometry is worth.

The MLP sees the flattened CNN map (not a global average), so where a structure lies on
the grid, i.e. the translation, reaches it. The covariance is diagonal,
``diag(exp(log_var))`` plus the config's floors, scaled by ``cov_scale``; training fits the
log-variances with a Gaussian negative log-likelihood on the detached pose error
(:func:`regress_nll`), so the uncertainty never pulls the pose.
"""

from __future__ import annotations

import torch
from torch import nn

from network.backbone import make_norm
from network.se2 import wrap_angle

__all__ = ["LOG_VAR_RANGE", "RegressHead", "regress_nll"]

#: Clamp of the predicted log-variances (natural log of m^2 / rad^2).
LOG_VAR_RANGE = (-14.0, 4.0)


def _down(c_in: int, c_out: int, norm: str) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, 2, 1, bias=False), make_norm(norm, c_out), nn.ReLU(inplace=True))


class RegressHead(nn.Module):
    """Two BEV descriptor maps -> pose ``(x, y, theta)`` and log-variances.

    Args:
        c_in: channels of one frame's map (the descriptor dimension).
        rows, cols: BEV map size (multiples of 16).
        widths: channels of the four stride-2 convolutions.
        hidden: width of the MLP's hidden layer.
        norm: "batch" or "group".
    """

    def __init__(self, c_in: int, rows: int, cols: int, widths=(64, 64, 96, 96), hidden: int = 128, norm="batch"):
        super().__init__()
        layers, c = [], 2 * c_in
        for w in widths:
            layers.append(_down(c, w, norm))
            c = w
        self.cnn = nn.Sequential(*layers)
        n = c * (rows // 2 ** len(widths)) * (cols // 2 ** len(widths))
        self.mlp = nn.Sequential(nn.Flatten(), nn.Linear(n, hidden), nn.ReLU(inplace=True))
        self.pose = nn.Linear(hidden, 3)
        self.log_var = nn.Linear(hidden, 3)  # fed a detached hidden layer: the NLL trains this layer only
        for layer in (self.pose, self.log_var):  # start at zero motion, unit variance
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, desc_i: torch.Tensor, desc_j: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """desc_i, desc_j (B, C, rows, cols) -> ``xi`` (B, 3) = (x m, y m, theta rad), ``log_var`` (B, 3)."""
        h = self.mlp(self.cnn(torch.cat([desc_i, desc_j], dim=1)))
        return self.pose(h), self.log_var(h.detach()).clamp(*LOG_VAR_RANGE)


def regress_nll(xi: torch.Tensor, log_var: torch.Tensor, xi_gt: torch.Tensor) -> torch.Tensor:
    """Gaussian negative log-likelihood of the detached error ``xi - xi_gt`` (batch mean).

    Args:
        xi: (B, 3) predicted (x, y, theta); log_var: (B, 3); xi_gt: (B, 3) the truth.
    Only ``log_var`` receives a gradient. The angle error is wrapped to (-pi, pi].
    """
    e = (xi - xi_gt).detach()
    e = torch.cat([e[:, :2], wrap_angle(e[:, 2:])], dim=1)
    return 0.5 * (e**2 * torch.exp(-log_var) + log_var).sum(dim=1).mean()
