"""Run odometry over one recorded sequence.

SEQUENCE_DIR is a sequence in any supported layout (simulator output, KITTI odometry, a KITTI
raw drive or its date directory, NCLT, Oxford RobotCar; see `bevfg data check`). Each frame
is encoded once and matched with up to K previous frames (the graph config's max_visual_edges); the relative poses
feed the GTSAM sliding-window graph. OUT receives raw/online/smoothed/batch trajectories
(KITTI and TUM), edges.csv, metrics.json and a printed table when ground truth exists,
plots, the resolved config and report.md.

Defaults: with a three-axis gyro log (the sequence's own imu.csv, or --imu's) the front end
bev-dwpvo-ground — the shipped levelled model (models/bevdwpvo-cpu-level, each frame lifted at
the gyro's pitch and roll), its steps' forward motion refined by a ground tracker, their
lateral motion that of a vehicle rolling without side slip; without one the image-only model
(models/bevdwpvo-cpu) as bev-dwpvo. Both through ONNX Runtime, the default graph config, the
model's recommended frame stride.
"""

from __future__ import annotations

import argparse

from bevfg.commands.overrides import RUN_OPTION_KEYS, add_overrides_argument, apply_run_overrides

__all__ = ["RUN_OPTION_KEYS", "add_arguments", "add_overrides", "add_run_options", "options_from_args", "run"]
from bevfg.pipeline.run import RunOptions


def add_run_options(parser: argparse.ArgumentParser, backend_flag: str = "--backend") -> None:
    """Flags shared by `bevfg run` and `bevfg batch` (where --backend picks local/Ray workers)."""
    d = RunOptions()
    parser.add_argument(
        "--frontend",
        default=d.frontend,
        help="front end (default auto: bev-dwpvo-ground when the run has a three-axis gyro log and no "
        "--model, else bev-dwpvo)",
    )
    parser.add_argument(
        "--model",
        default=d.model,
        help="model directory or checkpoint (default: the shipped model; for bev-dwpvo the levelled "
        "models/bevdwpvo-cpu-level when the run has a three-axis gyro log, else models/bevdwpvo-cpu)",
    )
    parser.add_argument(
        backend_flag, dest="backend", default=d.backend, choices=("onnx", "torch"), help="inference backend"
    )
    parser.add_argument(
        "--config",
        "--graph",
        dest="graph",
        default=d.graph,
        help="graph config: a name in configs/graph/ or a YAML path (--graph is the same flag)",
    )
    parser.add_argument(
        "--set",
        dest="set_overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="the same as a trailing KEY=VALUE (repeatable; kept for older scripts)",
    )
    parser.add_argument("--wheel", default=d.wheel, help="wheel.csv to fuse, or 'auto' for the sequence's own log")
    parser.add_argument(
        "--imu",
        default=d.imu,
        help="imu.csv (gyro) to fuse, or 'auto' for the sequence's own log; a levelled model takes "
        "its pitch and roll from this file, else from the sequence's own log",
    )
    parser.add_argument(
        "--stride", type=int, default=d.stride, help="use every Nth frame (default 0: the model's recommended stride)"
    )
    parser.add_argument("--start", type=int, default=d.start, help="first frame index")
    parser.add_argument("--end", type=int, default=d.end, help="last frame index (exclusive)")
    parser.add_argument(
        "--lengths",
        type=float,
        nargs="+",
        default=list(d.lengths),
        help="RTE/RRE segment lengths in metres (default: KITTI's 100..800, shorter paths adapt)",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def add_overrides(parser: argparse.ArgumentParser) -> None:
    """The trailing ``key=value`` overrides of `bevfg run` and `bevfg batch`."""
    add_overrides_argument(parser, RunOptions)


def options_from_args(args: argparse.Namespace) -> RunOptions:
    """The run options of the flags with the trailing (and ``--set``) ``key=value`` overrides applied.

    Raises ConfigError naming an unknown key and the valid ones (before any sequence is opened).
    """
    opts = RunOptions(
        frontend=args.frontend,
        model=args.model,
        backend=args.backend,
        graph=args.graph,
        wheel=args.wheel,
        imu=args.imu,
        stride=args.stride,
        start=args.start,
        end=args.end,
        lengths=tuple(args.lengths),
        plots=not args.no_plots,
    )
    return apply_run_overrides(opts, [*args.set_overrides, *getattr(args, "overrides", [])])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sequence", help="sequence directory")
    parser.add_argument("--out", required=True, help="output directory")
    add_run_options(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty OUT (an earlier run's files are replaced)"
    )
    add_overrides(parser)


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.pipeline.run import run_sequence

    check_out_dir(args.out, "run", args.force)
    result = run_sequence(args.sequence, args.out, options_from_args(args), progress=not args.no_progress)
    print(f"front end: {result.frontend} ({result.frontend_reason})")
    if result.skipped:
        print(f"skipped {len(result.skipped)} frame(s): " + "; ".join(f"{k}: {r}" for k, r in result.skipped[:5]))
    if result.table:
        print(result.table)
    else:
        print("no ground truth: trajectories written, no metrics")
    print(f"{result.frames_per_s:.1f} frames/s; report: {result.out / 'report.md'}")
    return 0
