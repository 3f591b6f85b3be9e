"""PNG figures of an evaluation (matplotlib, Agg canvas: no display, no global backend change).

- :func:`plot_trajectories`: estimates over ground truth, equal-aspect top view (x, y).
- :func:`plot_segment_errors`: RTE and RRE against segment length (KITTI protocol).
- :func:`plot_scale_along_path`: the paper's scale-drift figure, ``log2(d_i / d_i^GT)`` of
  consecutive segments against distance along the ground-truth path.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from bevfg.eval._checks import as_poses
from bevfg.eval.association import Association, associate
from bevfg.eval.evaluate import EvalResult
from bevfg.eval.scale import scale_drift
from bevfg.io.atomic import atomic_write_bytes
from bevfg.types import Trajectory


def save_png(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Render ``fig`` off-screen (Agg) and write it to ``path`` as a PNG, atomically."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())


#: (line style, width) of successive trajectories: later ones thinner, with other dashes, so a
#: trajectory identical to an earlier one still shows (e.g. visual_smoothed under visual_batch).
LINE_STYLES = (("-", 2.8), ("--", 2.2), ("-.", 1.8), (":", 2.4), ((0, (6, 2, 1, 2)), 1.4), ((0, (1, 1.5)), 1.0))
#: Open markers of successive trajectories, staggered along the path.
MARKERS = ("o", "s", "^", "v", "D", "x")


def draw_paths(ax, paths: dict[str, np.ndarray], *, n_markers: int = 8) -> None:
    """Draw each (N, 2) x, y path in its own colour, line style, width and open marker.

    Later paths are drawn on top, thinner and dashed; the markers of path k are shifted by
    k / len(MARKERS) of their spacing, so paths that coincide all stay visible.
    """
    for k, (name, xy) in enumerate(paths.items()):
        ls, lw = LINE_STYLES[k % len(LINE_STYLES)]
        every = max(1, len(xy) // n_markers)
        start = (k % len(MARKERS)) * every // len(MARKERS)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            ls=ls,
            lw=lw,
            color=f"C{k % 10}",
            marker=MARKERS[k % len(MARKERS)],
            ms=5,
            mfc="none",
            markevery=(start, every),
            label=name,
            zorder=3 + k,
        )


def fit_top_view(ax, xy: np.ndarray, margin: float = 0.05) -> tuple[float, float, float, float]:
    """Equal-aspect limits around the (N, 2) points ``xy``: ``margin`` of each axis' span on
    either side, at least 2 % of the larger span and 0.5 m. The axes box takes the data's
    shape. Returns the limits (x_min, x_max, y_min, y_max)."""
    lo, hi = np.nanmin(xy, axis=0), np.nanmax(xy, axis=0)
    span = hi - lo
    pad = np.maximum(margin * span, max(0.02 * float(np.max(span)), 0.5))
    lim = (lo[0] - pad[0], hi[0] + pad[0], lo[1] - pad[1], hi[1] + pad[1])
    ax.set_xlim(lim[0], lim[1])
    ax.set_ylim(lim[2], lim[3])
    ax.set_aspect("equal", adjustable="box")
    return lim


def top_view_figure(paths: dict[str, np.ndarray], title: str, reference: np.ndarray | None = None) -> Figure:
    """Equal-aspect top view of (N, 2) x, y paths, sized to their shape, the legend outside
    on the right; ``reference`` (M, 2), the ground truth, is drawn black below them with its
    start marked."""
    xy = np.concatenate([*paths.values(), *([] if reference is None else [reference])], axis=0)
    span = np.ptp(xy, axis=0) + 1.0
    height = float(np.clip(7.0 * span[1] / span[0], 2.5, 7.0))
    fig = Figure(figsize=(9, height + 1.0))
    ax = fig.add_subplot(1, 1, 1)
    if reference is not None:
        ax.plot(reference[:, 0], reference[:, 1], color="black", lw=2.0, label="ground truth", zorder=2)
        ax.plot(reference[0, 0], reference[0, 1], "ks", ms=7, label="start", zorder=2)
    draw_paths(ax, paths)
    fit_top_view(ax, xy)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.set_title(title)
    return fig


def trajectories_figure(
    gt: Trajectory | np.ndarray, ests: dict[str, Trajectory | np.ndarray], *, title: str = ""
) -> Figure:
    """The figure of :func:`plot_trajectories`: ground truth first, then each estimate."""
    paths = {name: as_poses(est, name)[:, :2, -1] for name, est in ests.items()}
    reference = as_poses(gt, "ground truth")[:, :2, -1]
    return top_view_figure(paths, title or "trajectories (top view)", reference)


def plot_trajectories(
    gt: Trajectory | np.ndarray, ests: dict[str, Trajectory | np.ndarray], path: str | Path, *, title: str = ""
) -> Path:
    """Top view (x, y) of the ground truth and each estimate, as given (align them first,
    e.g. with ``EvalResult.ate_se3.alignment.apply_poses``). Returns the PNG path."""
    return save_png(trajectories_figure(gt, ests, title=title), path)


def _headroom(values: list[float], factor: float = 1.15) -> float:
    finite = [v for v in values if np.isfinite(v)]
    top = max(finite, default=0.0)
    return top * factor if top > 0 else 1.0


def segment_errors_figure(results: dict[str, EvalResult]) -> Figure:
    """The figure of :func:`plot_segment_errors`: one legend entry per estimate, outside the axes."""
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(12, 4))
    ax_t, ax_r = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    handles, tops, planar = [], {ax_t: [], ax_r: []}, False
    for k, (name, r) in enumerate(results.items()):
        color = f"C{k % 10}"
        for rr, style in ((r.rte3d, "-o"), (r.rte2d, "--^")):
            if rr is None:
                continue
            planar |= rr is r.rte2d
            L = [p.length_m for p in rr.per_length]
            for ax, y in (
                (ax_t, [p.rte_pct for p in rr.per_length]),
                (ax_r, [p.rre_deg_per_100m for p in rr.per_length]),
            ):
                ax.plot(L, y, style, color=color, ms=4)
                tops[ax] += y
        handles.append(Line2D([], [], color=color, marker="o", ms=4, label=name))
    for ax, label in ((ax_t, "translation error [%]"), (ax_r, "rotation error [deg/100 m]")):
        ax.set_xlabel("segment length [m]")
        ax.set_ylabel(label)
        ax.set_ylim(0, _headroom(tops[ax]))
        ax.grid(alpha=0.3)
    ax_r.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    styles = "; solid: 3-D, dashed: SE(2)" if planar else ""
    fig.suptitle(f"relative errors by segment length (KITTI protocol{styles})")
    return fig


def plot_segment_errors(results: dict[str, EvalResult], path: str | Path) -> Path:
    """RTE (%) and RRE (deg/100 m) per segment length, one line per estimate (3-D solid,
    SE(2) dashed when computed). Returns the PNG path."""
    return save_png(segment_errors_figure(results), path)


def plot_scale_along_path(
    gt: Trajectory,
    ests: dict[str, Trajectory | EvalResult],
    path: str | Path,
    *,
    segment_m: float = 10.0,
    by: Association | str = Association.INDEX,
    tol: float = 0.01,
) -> Path:
    """The scale factor of local segment displacements, ``log2(d_i / d_i^GT)``, against the
    distance along the ground-truth path (the paper's scale-drift figure).

    A Trajectory value is associated with ``gt`` by ``by`` and cut into ``segment_m``
    segments (:func:`bevfg.eval.scale_drift`); an EvalResult value plots its own
    ``scale_drift`` (its segments, its association). Returns the PNG path.
    """
    fig = Figure(figsize=(10, 4))
    ax = fig.add_subplot(1, 1, 1)
    ax.axhline(0.0, color="black", lw=1.0)
    segs = set()
    for name, est in ests.items():
        if isinstance(est, EvalResult):
            sd = est.scale_drift
        else:
            a = associate(gt, est, by=by, tol=tol)
            sd = scale_drift(a.gt, a.est, segment_m=segment_m)
        segs.add(f"{sd.segment_m:g}")
        y = np.where(np.isfinite(sd.log2_ratio), sd.log2_ratio, np.nan)  # a still estimate: gap, not -inf
        ax.plot(sd.dist_mid_m, y, lw=1.2, label=f"{name} (D_scale {sd.d_scale:.4f})")
    ax.set_xlabel("distance along the ground-truth path [m]")
    ax.set_ylabel(r"$\log_2(d_i / d_i^{GT})$")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"scale factor along the path ({'/'.join(sorted(segs))} m segments)")
    return save_png(fig, path)
