"""PNG figures of an evaluation (matplotlib, Agg canvas: no display, no global backend change).

- :func:`plot_trajectories`: estimates over ground truth, top view (x, y).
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


def plot_trajectories(
    gt: Trajectory | np.ndarray, ests: dict[str, Trajectory | np.ndarray], path: str | Path, *, title: str = ""
) -> Path:
    """Top view (x, y) of the ground truth and each estimate, as given (align them first,
    e.g. with ``EvalResult.ate_se3.alignment.apply_poses``). Returns the PNG path."""
    fig = Figure(figsize=(7, 7))
    ax = fig.add_subplot(1, 1, 1)
    p = as_poses(gt, "ground truth")[:, :3, 3]
    ax.plot(p[:, 0], p[:, 1], color="black", lw=2.0, label="ground truth")
    ax.plot(p[0, 0], p[0, 1], "ks", ms=7, label="start")
    for name, est in ests.items():
        q = as_poses(est, name)[:, :3, 3]
        ax.plot(q[:, 0], q[:, 1], lw=1.2, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "trajectories (top view)")
    return save_png(fig, path)


def plot_segment_errors(results: dict[str, EvalResult], path: str | Path) -> Path:
    """RTE (%) and RRE (deg/100 m) per segment length, one line per estimate (3-D solid,
    SE(2) dashed when computed). Returns the PNG path."""
    fig = Figure(figsize=(11, 4))
    ax_t, ax_r = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for k, (name, r) in enumerate(results.items()):
        color = f"C{k % 10}"
        for rr, style, suffix in ((r.rte3d, "-o", ""), (r.rte2d, "--^", " (SE2)")):
            if rr is None:
                continue
            L = [p.length_m for p in rr.per_length]
            ax_t.plot(L, [p.rte_pct for p in rr.per_length], style, color=color, ms=4, label=name + suffix)
            ax_r.plot(L, [p.rre_deg_per_100m for p in rr.per_length], style, color=color, ms=4, label=name + suffix)
    for ax, label in ((ax_t, "translation error [%]"), (ax_r, "rotation error [deg/100 m]")):
        ax.set_xlabel("segment length [m]")
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    ax_t.legend(loc="best", fontsize=8)
    fig.suptitle("relative errors by segment length (KITTI protocol)")
    return save_png(fig, path)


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
