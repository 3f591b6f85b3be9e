"""Windowed soft matching of source keypoints against a dense target map (METHOD.md §2.4-2.5).

For each source keypoint: cosine similarity of its L2-normalised descriptor with every
L2-normalised target cell descriptor, cells outside a square window (half-width
``window_m``) around the keypoint's own position set to ``-inf`` (no probability mass
leaks outside), softmax with temperature tau (Eq. M), match position = the
probability-weighted mean of target cell centres (Eq. P2), and the match score
``M(p_c, p_m)`` = the probability map sampled bilinearly at that position.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from network.keypoints import Grid, sample_bilinear

__all__ = ["MatchResult", "soft_match"]


class MatchResult(NamedTuple):
    """Soft matches of N source keypoints.

    Attributes:
        xy: (B, N, 2) match positions in the target frame, metres.
        score: (B, N) ``M(p_c, p_m)``: the match probability at the match position.
        prob: (B, N, rows * cols) match distribution over the target cells.
    """

    xy: torch.Tensor
    score: torch.Tensor
    prob: torch.Tensor


def soft_match(
    desc_kp: torch.Tensor,
    desc_tgt: torch.Tensor,
    kp_xy: torch.Tensor,
    centres: torch.Tensor,
    grid: Grid,
    tau: float,
    window_m: float,
) -> MatchResult:
    """Match keypoint descriptors against a dense target descriptor map.

    Args:
        desc_kp: (B, N, C) source keypoint descriptors (any scale; normalised here).
        desc_tgt: (B, C, rows, cols) dense target descriptors.
        kp_xy: (B, N, 2) source keypoints, metres (the window is centred here).
        centres: (rows, cols, 2) cell centres, metres.
        grid: the BEV grid of both maps.
        tau: softmax temperature.
        window_m: half-width of the square search window, metres (>= half a cell, so the
            window always holds the cell under the keypoint).
    """
    B, C, H, W = desc_tgt.shape
    a = F.normalize(desc_kp, dim=-1)  # (B, N, C)
    b = F.normalize(desc_tgt.reshape(B, C, H * W), dim=1)  # (B, C, HW)
    sim = torch.bmm(a, b)  # (B, N, HW) cosine similarity
    ctr = centres.reshape(1, 1, H * W, 2).to(kp_xy.dtype)
    inside = ((ctr - kp_xy.unsqueeze(2)).abs() <= window_m).all(dim=-1)  # (B, N, HW)
    logits = torch.where(inside, sim / tau, torch.full_like(sim, float("-inf")))
    prob = F.softmax(logits, dim=-1)  # (B, N, HW)
    xy = torch.bmm(prob, centres.reshape(H * W, 2).to(prob.dtype).expand(B, H * W, 2))  # (B, N, 2)
    N = kp_xy.shape[1]
    prob_maps = prob.reshape(B * N, 1, H, W)
    score = sample_bilinear(prob_maps, xy.reshape(B * N, 1, 2), grid).reshape(B, N)
    return MatchResult(xy=xy, score=score, prob=prob)
