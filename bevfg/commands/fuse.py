"""Run the graph back end alone: on wheel/IMU logs, on a run directory's edges.csv, or both.

From logs only (no edges): dead reckoning through the same graph (wheel or speed factors and
the gyro). From a run directory of `bevfg run`: its front end's relative poses (edges.csv)
re-run through another graph config, with or without logs, without re-running the network.
Ground truth is optional (--gt FILE.tum; else the run's gt.tum, else the --sequence's).
OUT receives what `bevfg run` writes: raw/online/smoothed/batch trajectories (KITTI and TUM),
edges.csv, metrics.json and a printed table when ground truth exists, plots, config.yaml and
report.md. Trailing ``key=value`` overrides set a fuse option (``wheel=auto``, ``rate=20``,
as the flags) or a graph config value (``window=30``, ``graph.sensors.visual=false``), as on
`bevfg run`; ``--set KEY=VALUE`` is the same. A non-empty OUT is refused unless ``--force`` is
given (the rule of `bevfg run`).

Examples:

    bevfg fuse --wheel can_speed.csv --imu imu.csv --graph wheel_gyro --out runs/dr
    bevfg fuse --run runs/seq90 --graph wheel_gyro --sequence data/sim/sequences/90 \\
        --wheel auto --imu auto --out runs/seq90_fused
    bevfg fuse --run runs/seq90 --config wheel_gyro --out runs/seq90_w30 window=30 sequence=data/sim/sequences/90
"""

from __future__ import annotations

import argparse

from bevfg.pipeline.fuse import FuseOptions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bevfg.commands.overrides import add_overrides_argument

    d = FuseOptions()
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--run", dest="run_dir", default=d.run_dir, help="a bevfg run directory (its edges.csv)")
    parser.add_argument(
        "--sequence", default=d.sequence, help="a sequence directory: frame stamps, its own logs, ground truth"
    )
    parser.add_argument("--wheel", default=d.wheel, help="wheel.csv (speed-only allowed), or 'auto' (--sequence's)")
    parser.add_argument("--imu", default=d.imu, help="imu.csv (gyro), or 'auto' (--sequence's)")
    parser.add_argument("--gt", default=d.gt, help="ground truth TUM file (default: the run's gt.tum if any)")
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
        help="the same as a trailing KEY=VALUE (repeatable), e.g. --set window=30",
    )
    parser.add_argument(
        "--rate", type=float, default=d.rate, help="frames per second of a logs-only fuse with no other stamps"
    )
    parser.add_argument("--lengths", type=float, nargs="+", default=[], help="RTE/RRE segment lengths in metres")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty OUT (files of the same name are replaced)"
    )
    add_overrides_argument(parser, FuseOptions, "sensors.visual=false")


def options_from_args(args: argparse.Namespace) -> FuseOptions:
    """The fuse options of the flags with the trailing (and ``--set``) ``key=value`` overrides applied.

    Raises ConfigError naming an unknown key and the valid ones (before any input is read).
    """
    from bevfg.commands.overrides import apply_option_overrides

    opts = FuseOptions(
        run_dir=args.run_dir,
        sequence=args.sequence,
        wheel=args.wheel,
        imu=args.imu,
        gt=args.gt,
        graph=args.graph,
        rate=args.rate,
        lengths=tuple(args.lengths),
        plots=not args.no_plots,
    )
    return apply_option_overrides(opts, [*args.set_overrides, *args.overrides])


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.pipeline.fuse import fuse

    opts = options_from_args(args)
    check_out_dir(args.out, "fuse", args.force)
    result = fuse(args.out, opts)
    print(result.table if result.table else "no ground truth: trajectories written, no metrics")
    print(f"report: {result.out / 'report.md'}")
    return 0
