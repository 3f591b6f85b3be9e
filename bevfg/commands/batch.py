"""Run many sequences (and option variants) and print a summary table.

SPEC is a directory (every sequence under it, e.g. a dataset root or data/sim/test) or a
YAML file listing `sequences` and optional `variants` (name -> run options such as
`{wheel: auto, graph: wheel}`). Each job writes OUT/<variant>/<sequence>/ atomically;
rerunning skips finished jobs, so an interrupted batch resumes where it stopped. The
summary (per sequence and mean per variant, like the paper's tables) goes to
OUT/summary.txt and OUT/summary.json.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bevfg.commands.run import add_overrides, add_run_options

    parser.add_argument("spec", help="sequence directory / dataset root, or a batch YAML")
    parser.add_argument("--out", default=None, help="output directory (default: the YAML's 'out')")
    parser.add_argument("--workers", type=int, default=1, help="parallel worker processes (or Ray tasks)")
    parser.add_argument(
        "--backend",
        dest="batch_backend",
        default="local",
        choices=("local", "ray"),
        help="where jobs run: local worker processes or Ray tasks (pip install 'bevfg[ray]')",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster to run on (default: RAY_ADDRESS; neither: a local Ray with --workers CPUs); "
        "every node must see the sequences at the same path, results are written here",
    )
    add_run_options(parser, backend_flag="--inference-backend")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--force", action="store_true", help="write into a non-empty OUT that holds other files")
    add_overrides(parser)


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.commands.run import options_from_args
    from bevfg.errors import ConfigError
    from bevfg.pipeline.batch import jobs_from_spec, run_batch

    if args.address and args.batch_backend != "ray":
        raise ConfigError("batch: --address names a Ray cluster; it needs --backend ray")
    jobs, yaml_out = jobs_from_spec(args.spec, options_from_args(args))
    out = args.out or yaml_out
    if not out:
        raise ConfigError("batch: give --out (or 'out:' in the batch YAML)")
    check_out_dir(out, "batch", args.force)
    table, summary = run_batch(
        jobs, out, workers=args.workers, backend=args.batch_backend, progress=not args.no_progress, address=args.address
    )
    print(table)
    print(f"summary: {out}/summary.txt")
    return 1 if summary["failed"] else 0
