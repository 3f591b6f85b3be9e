"""Evaluate trajectories against ground truth: RTE, RRE, ATE (SE3/Sim3), log2(SE3/Sim3), D_scale.

Inputs are KITTI (12 numbers a line) or TUM (t x y z qx qy qz qw) files, or run directories
written by 'bevfg run' (raw/online/smoothed/batch and, when present, visual_smoothed/
visual_batch .txt/.tum; gt.txt/gt.tum when known).

  bevfg eval GT EST [EST ...]   the first file is the ground truth of every estimate; an
                                EST that is a run directory adds each of its variants
  bevfg eval RUNDIR [RUNDIR ...] each directory's variants against its own gt.*

KITTI ground-truth files are camera poses (y down): --camera-frame converts the ground-truth
file to body poses; --est-camera-frame the estimate files given too (never run directories,
which hold body poses). Association (--by auto): an estimate from a run directory (a file in
one, or the directory) is paired by the frame index of each pose (frames.txt, or edges.csv),
so a strided or partial run scores against a full ground-truth file; other estimates pose by
pose. Against 3-D ground truth the RTE/RRE/ATE columns are the KITTI devkit's in SE(3) (RTE/RRE
on the camera's poses: the mount --camera-frame converts with, else the run directory's
T_body_cam.txt), the "planar" columns SE(2) in the ground plane. Prints one table row per
estimate; with --out writes metrics.json and trajectories.png, segment_errors.png,
scale_along_path.png there.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.errors import BevfgError, MissingFileError
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body
from bevfg.types import Trajectory


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", type=Path, metavar="GT|EST|RUNDIR", help="trajectory files or run dirs")
    parser.add_argument("--times", type=Path, help="times.txt giving the stamps of every KITTI-format file")
    parser.add_argument("--out", type=Path, help="write metrics.json and the PNG plots into this directory")
    parser.add_argument(
        "--align",
        default="se3",
        choices=["none", "se3", "sim3", "se2", "sim2"],
        help="alignment of the estimates in the trajectory plot (the table always has SE3 and Sim3 ATE)",
    )
    parser.add_argument(
        "--by",
        default="auto",
        choices=["auto", "index", "frame", "time"],
        help="association: auto (default) = frame for estimates from a run directory, else index",
    )
    parser.add_argument("--tol", type=float, default=0.01, help="time association tolerance, s (default 0.01)")
    parser.add_argument(
        "--lengths",
        type=float,
        nargs="+",
        metavar="M",
        help="RTE/RRE segment lengths, m (default: 100..800 m, or short lengths for paths under 100 m)",
    )
    parser.add_argument("--step", type=int, default=10, help="segment start spacing, frames (default 10, devkit)")
    parser.add_argument(
        "--scale-first-m",
        type=float,
        metavar="M",
        help="scale each estimate by the first M metres of ground truth (the paper uses 10)",
    )
    parser.add_argument("--dscale-segment-m", type=float, default=10.0, help="D_scale segment length, m (default 10)")
    parser.add_argument(
        "--planar",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="force the SE(2) metrics on or off (default: automatic)",
    )
    parser.add_argument(
        "--camera-frame",
        action="store_true",
        help="the ground-truth file holds camera poses (KITTI ground truth): convert it to body poses",
    )
    parser.add_argument(
        "--est-camera-frame",
        action="store_true",
        help="the estimate files given hold camera poses too (run directories never do)",
    )
    parser.add_argument("--no-plots", action="store_true", help="with --out, write metrics.json only")


@dataclass(frozen=True)
class _Estimate:
    """One estimate to score: its body poses, how it is associated, and the camera mount whose
    poses the devkit's RTE/RRE are computed on (None: the body poses)."""

    traj: Trajectory
    by: str
    T_body_cam: np.ndarray | None


def _read_file(path: Path, args, camera_frame: bool) -> tuple[Trajectory, bool]:
    """(the trajectory of a file, body poses; whether it carries a run directory's frame ids)."""
    from bevfg.eval.report import with_run_frames
    from bevfg.io import read_trajectory

    traj = read_trajectory(path, times=args.times)
    if camera_frame:
        traj = Trajectory(traj.stamps, camera_to_body(traj.poses), traj.frame_ids)
    return with_run_frames(traj, path)


def _by(args, framed: bool) -> str:
    """The association of one estimate: --by, or for auto frame (run frame ids known) or index."""
    if args.by != "auto":
        return args.by
    return "frame" if framed else "index"


def _run_dir_groups(args, inputs: list[Path]) -> list[tuple[str, Trajectory, dict[str, _Estimate]]]:
    """Each run directory's variants against its own ``gt.*``, on its own camera's poses."""
    from bevfg.eval.report import is_run_dir, read_run_dir, run_frame_ids

    groups = []
    for p in inputs:
        if not is_run_dir(p):
            raise BevfgError(
                f"{p}: when the first input is a run directory every input must be one "
                "(give a ground-truth file first to compare files)"
            )
        run = read_run_dir(p, prefer_tum=args.by == "time")
        if run.gt is None:
            raise MissingFileError(p / "gt.txt", "ground truth (gt.txt or gt.tum; or give GT first)")
        ids = run_frame_ids(p)
        by = _by(args, ids is not None and len(ids) == len(run.gt))  # gt.* at the run's frames too
        ests = {k: _Estimate(v, by, run.T_body_cam) for k, v in run.estimates.items()}
        groups.append((p.name if len(inputs) > 1 else "", run.gt, ests))
    return groups


def _groups(args) -> list[tuple[str, Trajectory, dict[str, _Estimate]]]:
    """(group name, ground truth, {estimate name: estimate}) per ground truth.

    Against a ground-truth file the camera mount is the one ``--camera-frame`` converts it with
    (the devkit then scores the file's own camera poses), else the estimate's run directory's.
    """
    from bevfg.eval.report import estimate_names, read_camera_mount, read_run_dir, run_frame_ids

    inputs: list[Path] = list(args.inputs)
    for p in inputs:
        if not p.exists():
            raise MissingFileError(p, "trajectory file or run directory")
    if inputs[0].is_dir():
        return _run_dir_groups(args, inputs)
    gt, _ = _read_file(inputs[0], args, args.camera_frame)
    if len(inputs) < 2:
        raise BevfgError(f"{inputs[0]}: no estimate given (bevfg eval GT EST [EST ...])")

    def mount(run_dir: Path) -> np.ndarray | None:
        return T_BODY_CAM_FORWARD if args.camera_frame else read_camera_mount(run_dir)

    ests: dict[str, _Estimate] = {}
    files = [p for p in inputs[1:] if not p.is_dir()]
    names = dict(zip(files, estimate_names(files), strict=True))
    multi = sum(q.is_dir() for q in inputs[1:]) > 1
    for p in inputs[1:]:
        if p.is_dir():
            run = read_run_dir(p, prefer_tum=args.by == "time")
            by = _by(args, run_frame_ids(p) is not None)
            ests.update(
                {(f"{p.name}/{k}" if multi else k): _Estimate(v, by, mount(p)) for k, v in run.estimates.items()}
            )
        else:
            traj, framed = _read_file(p, args, args.est_camera_frame)
            ests[names[p]] = _Estimate(traj, _by(args, framed), mount(p.parent))
    return [("", gt, ests)]


def run(args: argparse.Namespace) -> int:
    from bevfg.eval import evaluate, format_table
    from bevfg.eval.report import write_report

    settings = {
        "inputs": [str(p) for p in args.inputs],
        "times": str(args.times) if args.times else None,
        "by": args.by,
        "tol_s": args.tol,
        "lengths_m": args.lengths,
        "step_frames": args.step,
        "scale_first_m": args.scale_first_m,
        "dscale_segment_m": args.dscale_segment_m,
        "planar": args.planar,
        "camera_frame": args.camera_frame,
        "est_camera_frame": args.est_camera_frame,
        "align_plot": args.align,
    }
    kwargs = dict(
        tol=args.tol,
        planar=args.planar,
        scale_first_m=args.scale_first_m,
        lengths=args.lengths,
        step=args.step,
        dscale_segment_m=args.dscale_segment_m,
    )
    table_rows = {}
    for group, gt, ests in _groups(args):
        results = {}
        for name, e in ests.items():
            try:
                results[name] = evaluate(gt, e.traj, associate=e.by, T_body_cam=e.T_body_cam, **kwargs)
            except BevfgError as e:
                raise BevfgError(f"{(group + '/') if group else ''}{name}: {e}") from e
        table_rows.update({(f"{group}/{k}" if group else k): r for k, r in results.items()})
        if args.out is not None:
            out = args.out / group if group else args.out
            written = write_report(out, gt, results, align=args.align, settings=settings, plots=not args.no_plots)
            for path in written.values():
                print(f"wrote {path}")
    print(format_table(table_rows))
    if args.out is None:
        print("(pass --out DIR to write metrics.json and the plots)")
    return 0
