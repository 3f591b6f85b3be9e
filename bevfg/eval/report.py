"""Files around an evaluation: run directories in, ``metrics.json`` and PNG plots out.

A run directory (written by ``bevfg run``) holds the variants ``raw``, ``online``,
``smoothed``, ``batch`` (and ``visual_smoothed``, ``visual_batch`` when other sensors were
fused) as KITTI (``NAME.txt``) and/or TUM (``NAME.tum``) files of body
poses, ``gt.txt`` / ``gt.tum`` (body-frame ground truth) when known, and the sequence's frame
index of every pose: ``frames.txt`` (one a line), or else the frames of ``edges.csv``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, MissingFileError
from bevfg.eval._checks import as_poses
from bevfg.eval.alignment import Align
from bevfg.eval.evaluate import EvalResult, evaluate
from bevfg.eval.metrics import ate
from bevfg.io import atomic_write_text, read_trajectory
from bevfg.io._text import format_row, read_numeric_table
from bevfg.types import Trajectory

#: The trajectory variants of a run directory, in table order (the order ``bevfg run`` prints).
RUN_VARIANTS: tuple[str, ...] = ("raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch")
#: The file of a run directory that lists the sequence frame index of each pose, one a line.
FRAMES_FILE = "frames.txt"
#: The file of a run directory holding the camera mount ``T_body_cam`` (4 lines of 4 numbers).
MOUNT_FILE = "T_body_cam.txt"


def write_camera_mount(run_dir: str | Path, T_body_cam: np.ndarray) -> Path:
    """Write the (4, 4) camera mount of a run into ``run_dir``/:data:`MOUNT_FILE`."""
    rows = np.asarray(T_body_cam, dtype=np.float64).reshape(4, 4)
    return atomic_write_text(Path(run_dir) / MOUNT_FILE, "".join(format_row(r) + "\n" for r in rows))


def read_camera_mount(run_dir: str | Path) -> np.ndarray | None:
    """The (4, 4) camera mount written by :func:`write_camera_mount`, or None without the file."""
    p = Path(run_dir) / MOUNT_FILE
    if not p.is_file():
        return None
    values = read_numeric_table(p, 4, "camera mount").values
    if values.shape != (4, 4):
        raise InputFileError(p, f"expected 4 lines of 4 numbers, found {len(values)} lines")
    return values


def run_frame_ids(run_dir: str | Path) -> np.ndarray | None:
    """The sequence frame index (K,) of each pose of a run directory's trajectories, or None.

    Read from ``frames.txt``; a directory written before that file existed gives the sorted
    frames of ``edges.csv`` (columns ``i``, ``j``), which are the poses' frames when every
    frame has an edge. None when neither file is there.
    """
    p = Path(run_dir)
    if (p / FRAMES_FILE).is_file():
        return read_numeric_table(p / FRAMES_FILE, 1, "frame index").values[:, 0].astype(np.int64)
    if (p / "edges.csv").is_file():
        with open(p / "edges.csv", newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        if rows and "i" in rows[0] and "j" in rows[0]:
            return np.unique([int(float(r[k])) for r in rows for k in ("i", "j")])
    return None


def with_run_frames(traj: Trajectory, path: Path) -> tuple[Trajectory, bool]:
    """``traj`` read from ``path`` with the frame ids of the run directory holding it, when
    that directory lists as many frames as ``traj`` has poses; and whether it did."""
    ids = run_frame_ids(path.parent)
    if ids is None or len(ids) != len(traj):
        return traj, False
    return Trajectory(traj.stamps, traj.poses, ids), True


@dataclass(frozen=True)
class RunDir:
    """The trajectories found in a run directory.

    Attributes:
        path: the directory.
        gt: body-frame ground truth, or None when the directory has no ``gt.*``.
        estimates: variant name -> trajectory, in :data:`RUN_VARIANTS` order.
        files: name -> the file each trajectory was read from.
        T_body_cam: (4, 4) camera mount of the run (:data:`MOUNT_FILE`), or None.
    """

    path: Path
    gt: Trajectory | None
    estimates: dict[str, Trajectory]
    files: dict[str, Path]
    T_body_cam: np.ndarray | None = None


def _pick(path: Path, stem: str, prefer_tum: bool) -> Path | None:
    order = (".tum", ".txt") if prefer_tum else (".txt", ".tum")
    for ext in order:
        p = path / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


def is_run_dir(path: str | Path) -> bool:
    """True for a directory holding at least one variant or ground-truth file."""
    p = Path(path)
    return p.is_dir() and any(_pick(p, s, True) for s in (*RUN_VARIANTS, "gt"))


def read_run_dir(path: str | Path, *, prefer_tum: bool = True) -> RunDir:
    """Read the variants (and ground truth) of a run directory.

    TUM files are preferred (they carry timestamps); KITTI files get frame indices as
    stamps. Every trajectory gets the run's frame ids (:func:`run_frame_ids`) where they
    fit. Raises MissingFileError when the directory has no variant file.
    """
    p = Path(path)
    if not p.is_dir():
        raise MissingFileError(p, "run directory")
    files = {s: f for s in RUN_VARIANTS if (f := _pick(p, s, prefer_tum)) is not None}
    if not files:
        names = ", ".join(f"{s}.txt/.tum" for s in RUN_VARIANTS)
        raise MissingFileError(p, f"trajectory files ({names})")
    gt_file = _pick(p, "gt", prefer_tum)
    if gt_file is not None:
        files = {"gt": gt_file, **files}
    trajs = {s: with_run_frames(read_trajectory(f), f)[0] for s, f in files.items()}
    gt = trajs.pop("gt", None)
    return RunDir(p, gt, trajs, files, read_camera_mount(p))


def evaluate_many(gt: Trajectory, estimates: dict[str, Trajectory], **kwargs) -> dict[str, EvalResult]:
    """:func:`bevfg.eval.evaluate` of every estimate against one ground truth (same options)."""
    return {name: evaluate(gt, est, **kwargs) for name, est in estimates.items()}


def write_report(
    out_dir: str | Path,
    gt: Trajectory,
    results: dict[str, EvalResult],
    *,
    align: Align | str = Align.SE3,
    settings: dict | None = None,
    plots: bool = True,
) -> dict[str, Path]:
    """Write ``metrics.json`` and (unless ``plots`` is False) ``trajectories.png``,
    ``segment_errors.png`` and ``scale_along_path.png`` into ``out_dir``.

    The trajectory plot shows each evaluated estimate (associated, scaled if asked)
    after ``align`` to its ground truth. Returns name -> written path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mode = Align.parse(align)
    doc = {
        "settings": dict(settings or {}),
        "estimates": {name: r.to_dict() for name, r in results.items()},
    }
    written = {"metrics": atomic_write_text(out / "metrics.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")}
    if not plots or not results:
        return written
    from bevfg.eval import plots as P  # matplotlib only when plotting

    aligned = {}
    for name, r in results.items():
        sim = ate(r.gt, r.est, align=mode).alignment
        aligned[name] = Trajectory(r.est.stamps, sim.apply_poses(as_poses(r.est, name)))
    written["trajectories"] = P.plot_trajectories(
        gt, aligned, out / "trajectories.png", title=f"trajectories, {mode.value} aligned (top view)"
    )
    written["segment_errors"] = P.plot_segment_errors(results, out / "segment_errors.png")
    written["scale_along_path"] = P.plot_scale_along_path(gt, results, out / "scale_along_path.png")
    return written


def estimate_names(paths: Sequence[Path]) -> list[str]:
    """Short unique names for estimate files: the stem, or parent/stem when stems repeat."""
    stems = [p.stem for p in paths]
    return [f"{p.parent.name}/{p.stem}" if stems.count(p.stem) > 1 else p.stem for p in paths]
