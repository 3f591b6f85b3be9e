"""Pipeline figures that the evaluation suite does not draw: BEV keypoint matches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bevfg.eval.plots import save_png


def plot_bev_matches(
    w_valid: np.ndarray,
    kpts_i: np.ndarray,
    kpts_j: np.ndarray,
    weights: np.ndarray,
    extent: tuple[float, float, float, float],
    path: str | Path,
    title: str = "",
) -> Path:
    """Keypoints of frame i and their soft matches in frame j over frame i's W_valid map.

    Args:
        w_valid: (rows, cols) validity map; rows along body x (forward), cols along body y.
        kpts_i, kpts_j: (N, 2) body-frame BEV metres (x, y).
        weights: (N,) Procrustes weights; line opacity and colour follow them.
        extent: (x_min, x_max, y_min, y_max) of the grid, metres.
    """
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection

    x_min, x_max, y_min, y_max = extent
    w = np.asarray(weights, dtype=np.float64)
    wn = w / max(float(w.max()), 1e-12)
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(w_valid, origin="lower", extent=(y_min, y_max, x_min, x_max), cmap="gray", vmin=0, vmax=1)
    segs = np.stack([kpts_i[:, ::-1], kpts_j[:, ::-1]], axis=1)  # (N, 2, 2) as (y, x)
    colours = colormaps["plasma"](wn)
    colours[:, 3] = 0.15 + 0.85 * wn
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=1.2))
    ax.scatter(kpts_i[:, 1], kpts_i[:, 0], s=6 + 20 * wn, c="cyan", label="keypoints (frame i)")
    ax.scatter(kpts_j[:, 1], kpts_j[:, 0], s=6 + 20 * wn, c="orange", marker="x", label="matches (frame j)")
    ax.set_xlim(y_max, y_min)  # left of the vehicle on the left
    ax.set_ylim(x_min, x_max)
    ax.set_xlabel("body y (m, left)")
    ax.set_ylabel("body x (m, forward)")
    ax.set_title(title or "BEV keypoint matches")
    ax.legend(loc="upper right", fontsize=7)
    return save_png(fig, path, dpi=110)


def plot_trajectories_no_gt(ests: dict, path: str | Path) -> Path:
    """Top view of the estimated trajectories of a sequence without ground truth."""
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot(1, 1, 1)
    for name, tr in ests.items():
        p = tr.poses[:, :2, -1]
        ax.plot(p[:, 0], p[:, 1], lw=1.2, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("estimated trajectories (no ground truth)")
    return save_png(fig, path, dpi=110)
