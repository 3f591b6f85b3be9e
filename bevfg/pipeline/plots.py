"""Pipeline figures that the evaluation suite does not draw: BEV keypoint matches, and the
trajectories of a sequence without ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bevfg.eval.plots import save_png, top_view_figure


def bev_matches_figure(
    w_valid: np.ndarray,
    kpts_i: np.ndarray,
    kpts_j: np.ndarray,
    weights: np.ndarray,
    extent: tuple[float, float, float, float],
    title: str = "",
) -> Figure:
    """Keypoints of frame i and their soft matches in frame j over frame i's W_valid map
    (the grey background: the network's per-cell validity weight, 0..1, that scales every
    match weight), with a colour bar for it and one for the match weights.

    Args:
        w_valid: (rows, cols) validity map; rows along body x (forward), cols along body y.
        kpts_i, kpts_j: (N, 2) body-frame BEV metres (x, y).
        weights: (N,) Procrustes weights; line opacity and colour follow them.
        extent: (x_min, x_max, y_min, y_max) of the grid, metres.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    x_min, x_max, y_min, y_max = extent
    w = np.asarray(weights, dtype=np.float64)
    wn = w / max(float(w.max()), 1e-12)
    fig = Figure(figsize=(7.2, 5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    img = ax.imshow(w_valid, origin="lower", extent=(y_min, y_max, x_min, x_max), cmap="gray", vmin=0, vmax=1)
    segs = np.stack([kpts_i[:, ::-1], kpts_j[:, ::-1]], axis=1)  # (N, 2, 2) as (y, x)
    colours = colormaps["plasma"](wn)
    colours[:, 3] = 0.15 + 0.85 * wn
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=1.2))
    fig.colorbar(img, ax=ax, fraction=0.05, label="W_valid of frame i (validity weight)")
    lines = ScalarMappable(Normalize(0.0, 1.0), cmap="plasma")
    fig.colorbar(lines, ax=ax, fraction=0.05, label="match weight / largest")
    ax.scatter(kpts_i[:, 1], kpts_i[:, 0], s=6 + 20 * wn, c="cyan", label="keypoints (frame i)")
    ax.scatter(kpts_j[:, 1], kpts_j[:, 0], s=6 + 20 * wn, c="orange", marker="x", label="matches (frame j)")
    ax.set_xlim(y_max, y_min)  # left of the vehicle on the left
    ax.set_ylim(x_min, x_max)
    ax.set_xlabel("body y (m, left)")
    ax.set_ylabel("body x (m, forward)")
    ax.set_title(title or "BEV keypoint matches")
    ax.legend(loc="upper right", fontsize=7)
    return fig


def plot_bev_matches(
    w_valid: np.ndarray,
    kpts_i: np.ndarray,
    kpts_j: np.ndarray,
    weights: np.ndarray,
    extent: tuple[float, float, float, float],
    path: str | Path,
    title: str = "",
) -> Path:
    """:func:`bev_matches_figure` written to ``path`` as a PNG."""
    return save_png(bev_matches_figure(w_valid, kpts_i, kpts_j, weights, extent, title), path, dpi=110)


def trajectories_no_gt_figure(ests: dict) -> Figure:
    """Equal-aspect top view of the estimated trajectories of a sequence without ground truth."""
    paths = {name: tr.poses[:, :2, -1] for name, tr in ests.items()}
    return top_view_figure(paths, "estimated trajectories (no ground truth)")


def plot_trajectories_no_gt(ests: dict, path: str | Path) -> Path:
    """:func:`trajectories_no_gt_figure` written to ``path`` as a PNG."""
    return save_png(trajectories_no_gt_figure(ests), path, dpi=110)
