"""BEV cell coordinates, block soft-argmax keypoints and bilinear sampling (paper Sec. III-B).

One convention for cells, sampling and metres: a BEV map ``(B, C, rows, cols)`` has
row r along body x and column c along body y; the cell's coordinate is its centre
``(x_min + (r + 0.5) cell, y_min + (c + 0.5) cell)``. Keypoints and matches are always
carried in **metres** ``(x, y)``. Sampling uses ``grid_sample(align_corners=False)``,
whose normalised coordinate -1/+1 is the outer edge of the first/last cell, so the
metre -> normalised map is the same affine map for every use.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from network.config import NetworkConfig

__all__ = ["Grid", "block_soft_argmax", "cell_centres", "grid_of", "metres_to_normalised", "sample_bilinear"]


class Grid(NamedTuple):
    """A BEV grid: near/right edges (metres), cell size (metres) and its shape."""

    x_min: float
    y_min: float
    cell: float
    rows: int
    cols: int


def grid_of(cfg: NetworkConfig) -> Grid:
    """The :class:`Grid` of a network config."""
    return Grid(cfg.x_min, cfg.y_min, cfg.cell, cfg.bev_rows, cfg.bev_cols)


def cell_centres(grid: Grid, dtype=torch.float32, device=None) -> torch.Tensor:
    """(rows, cols, 2) metres ``(x, y)`` of every cell centre."""
    x = grid.x_min + (torch.arange(grid.rows, dtype=dtype, device=device) + 0.5) * grid.cell
    y = grid.y_min + (torch.arange(grid.cols, dtype=dtype, device=device) + 0.5) * grid.cell
    xx, yy = torch.meshgrid(x, y, indexing="ij")
    return torch.stack([xx, yy], dim=-1)


def block_soft_argmax(w_pos: torch.Tensor, centres: torch.Tensor, block: int) -> torch.Tensor:
    """One keypoint per ``block x block`` cells: the softmax(W_pos)-weighted mean cell centre (Eq. P1).

    Args:
        w_pos: (B, 1, rows, cols) position logits.
        centres: (rows, cols, 2) cell centres in metres (:func:`cell_centres`).
        block: block size in cells (divides rows and cols).
    Returns:
        (B, N, 2) keypoints in metres, N = (rows / block) * (cols / block), blocks in
        row-major order.
    """
    B, _, H, W = w_pos.shape
    hb, wb = H // block, W // block
    logits = w_pos.reshape(B, hb, block, wb, block).permute(0, 1, 3, 2, 4).reshape(B, hb * wb, block * block)
    prob = F.softmax(logits, dim=-1)  # (B, N, k*k)
    xy = centres.to(w_pos.dtype).reshape(hb, block, wb, block, 2).permute(0, 2, 1, 3, 4)
    xy = xy.reshape(1, hb * wb, block * block, 2)  # (1, N, k*k, 2)
    return (prob.unsqueeze(-1) * xy).sum(dim=2)  # (B, N, 2)


def metres_to_normalised(xy: torch.Tensor, grid: Grid) -> torch.Tensor:
    """Metres ``(x, y)`` (..., 2) -> grid_sample coordinates (..., 2) = (col, row) in [-1, 1]."""
    nx = 2.0 * (xy[..., 0] - grid.x_min) / (grid.rows * grid.cell) - 1.0  # rows <-> x
    ny = 2.0 * (xy[..., 1] - grid.y_min) / (grid.cols * grid.cell) - 1.0  # cols <-> y
    return torch.stack([ny, nx], dim=-1)


def sample_bilinear(maps: torch.Tensor, xy: torch.Tensor, grid: Grid) -> torch.Tensor:
    """Bilinear samples of ``maps`` (B, C, rows, cols) at metres ``xy`` (B, N, 2) -> (B, N, C).

    Positions beyond the outer cell centres take the border value.
    """
    g = metres_to_normalised(xy, grid).unsqueeze(1).to(maps.dtype)  # (B, 1, N, 2)
    out = F.grid_sample(maps, g, mode="bilinear", padding_mode="border", align_corners=False)  # (B, C, 1, N)
    return out[:, :, 0, :].transpose(1, 2)
