"""Windowed soft matching of source keypoints against a dense target map (paper Sec. III-C).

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
    if torch.onnx.is_in_onnx_export():
        b = _normalize_channels(desc_tgt.reshape(B, C, H * W))  # (B, C, HW)
        inside = _window_separable(kp_xy, centres.to(kp_xy.dtype), window_m)  # (B, N, HW)
    else:
        b = F.normalize(desc_tgt.reshape(B, C, H * W), dim=1)  # (B, C, HW)
        ctr = centres.reshape(1, 1, H * W, 2).to(kp_xy.dtype)
        inside = ((ctr - kp_xy.unsqueeze(2)).abs() <= window_m).all(dim=-1)  # (B, N, HW)
    sim = torch.bmm(a, b)  # (B, N, HW) cosine similarity
    logits = torch.where(inside, sim / tau, torch.full_like(sim, float("-inf")))
    prob = F.softmax(logits, dim=-1)  # (B, N, HW)
    xy = torch.bmm(prob, centres.reshape(H * W, 2).to(prob.dtype).expand(B, H * W, 2))  # (B, N, 2)
    N = kp_xy.shape[1]
    prob_maps = prob.reshape(B * N, 1, H, W)
    score = sample_bilinear(prob_maps, xy.reshape(B * N, 1, 2), grid).reshape(B, N)
    return MatchResult(xy=xy, score=score, prob=prob)


# Export-only forms of two steps of soft_match (chosen while exporting to ONNX; training and
# the torch backend keep the forms above). ONNX Runtime 1.32 on one CPU thread: ReduceL2
# over the channel axis of (1, 248, 4096) takes 3-4 ms, the same sum of squares as a MatMul
# with a row of ones ~0.4 ms; the (B, N, HW, 2) window test 4-5 ms, its separable form < 1 ms.


def _normalize_channels(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """``F.normalize(x, dim=1)`` for x (B, C, L), the squared norm summed by a MatMul (same value up to rounding)."""
    ones = torch.ones(1, x.shape[1], dtype=x.dtype, device=x.device)
    norm = torch.matmul(ones, x * x).sqrt()  # (B, 1, L)
    return x / norm.clamp(min=eps)


def _window_separable(kp_xy: torch.Tensor, centres: torch.Tensor, window_m: float) -> torch.Tensor:
    """The window mask of :func:`soft_match`, (B, N, rows*cols) bool, as row test & column test.

    Exact (the same float comparisons) because ``centres`` is a grid: x varies with the row
    only, y with the column only (:func:`network.keypoints.cell_centres`).
    """
    B, N = kp_xy.shape[:2]
    H, W = centres.shape[:2]
    x, y = centres[:, 0, 0], centres[0, :, 1]  # (rows,), (cols,)
    in_x = (x.view(1, 1, H, 1) - kp_xy[..., 0:1].unsqueeze(-1)).abs() <= window_m  # (B, N, rows, 1)
    in_y = (y.view(1, 1, 1, W) - kp_xy[..., 1:2].unsqueeze(-1)).abs() <= window_m  # (B, N, 1, cols)
    return (in_x & in_y).reshape(B, N, H * W)
