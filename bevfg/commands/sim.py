"""Render synthetic driving sequences in the KITTI odometry layout, with wheel and IMU logs.

Either a named preset (a set of sequences with its own seed range; finished sequences
are skipped, so an interrupted run resumes):

    bevfg sim --preset train --out data/sim
    bevfg sim --preset demo --out data/sim camera.width=1216 camera.height=384

or one sequence from a config file:

    bevfg sim --config configs/sim/default.yaml --seed 5 --frames 200 --out data/sim --name 00

Trailing ``key=value`` arguments override config values (dotted keys for sections,
e.g. ``world.slope=0.05 depth=true``; for presets ``preset.count=2`` changes the
preset itself). Presets: train (seeds 1000+, sequences 00-19), val (2000+, 20-23),
test (3000+, 30-33), demo (9000, 90); with KITTI's grey camera and the new look train_kitti
(4000+, 40-51), val_kitti (4100+, 60-61) and the ablation sets abl_kitti_* (4200-4202,
70-84). See docs/sim.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    from bevfg.sim.config import PRESETS

    src.add_argument("--preset", choices=PRESETS, help="render a named set of sequences (configs/sim/presets/)")
    src.add_argument("--config", type=Path, help="SimConfig YAML file for a single sequence")
    parser.add_argument("--out", type=Path, required=True, help="output root (gets sequences/ and poses/)")
    parser.add_argument("--seed", type=int, default=0, help="seed of a single sequence (with --config)")
    parser.add_argument("--frames", type=int, help="number of frames (overrides the config's frames)")
    parser.add_argument("--name", default="00", help="sequence name, the NN of sequences/NN (with --config)")
    parser.add_argument(
        "--force",
        action="store_true",
        help="re-render sequences that are already complete; write into an OUT that holds other files",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=0,
        help="cores for ray casting and shading (0 = all; shading uses n - 1 helper processes)",
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.sim import is_complete, load_preset, load_sim_config, render_preset, simulate

    overrides = list(args.overrides)
    if args.frames is not None:
        overrides.append(f"frames={args.frames}")
    if args.preset:
        load_preset(args.preset, overrides)  # a bad override fails before the directory is looked at
    check_out_dir(args.out, "sim", args.force)
    if args.preset:
        paths = render_preset(args.preset, args.out, overrides, force=args.force, nthreads=args.threads)
        print(f"preset {args.preset}: {len(paths)} sequences in {args.out / 'sequences'}")
        return 0
    cfg = load_sim_config(args.config, overrides)
    if not args.force and is_complete(args.out, args.name, args.seed, cfg):
        print(f"{args.out / 'sequences' / args.name}: already complete (use --force to re-render)")
        return 0
    path = simulate(cfg, args.out, args.name, args.seed, nthreads=args.threads)
    print(f"wrote {path}")
    return 0
