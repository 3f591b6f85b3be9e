"""Fine-tune a learned front end on your own unlabelled footage (self-supervised).

MODEL is a model directory (models/bevdwpvo-cpu) or a training checkpoint; each SEQ a sequence
directory (or a dataset root: all its sequences; globs allowed). No ground truth is read: the pair
targets are pseudo-labels, --labels speed (the sequence's speed log and yaw rate dead-reckoned
over each frame interval), geometric (the training-free mono-ground front end's steps) or auto
(speed where the sequence has a speed log, else geometric), each pair weighted by the labels'
confidence. OUT becomes a model directory for `bevfg run SEQ --frontend bev-dwpvo --model OUT`
(model.pt, model_card.json, the ONNX pair) with the training run in OUT/train. Any value of the
adaptation config can be overridden as key=value (steps=300 lr=1e-4 onnx=false); --config reads
them from a YAML file. Rerunning the same command resumes from OUT/train/last.ckpt.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from bevfg.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # One positional list (MODEL, SEQ ..., key=value ...), named as the CLI's trailing overrides so that
    # they may follow any flag; split_inputs takes it apart.
    parser.add_argument(
        "overrides", nargs="+", metavar="MODEL SEQ", help="the model, the sequences, then key=value overrides"
    )
    parser.add_argument("--out", required=True, help="model directory to write (and resume)")
    parser.add_argument("--labels", choices=("speed", "geometric", "auto"), default=None,
                        help="pseudo-label source (default auto)")  # fmt: skip
    parser.add_argument("--config", default=None, help="adaptation config YAML (fields of AdaptConfig)")
    parser.add_argument("--fresh", action="store_true", help="delete OUT's earlier adaptation and start over")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true", help="write into an OUT that holds other files")


def split_inputs(inputs: list[str]) -> tuple[str, list[str], list[str]]:
    """(MODEL, [SEQ ...], [key=value ...]) of the positional arguments (an existing path is never an override)."""
    overrides = [a for a in inputs if "=" in a and not Path(a).exists()]
    paths = [a for a in inputs if a not in overrides]
    if len(paths) < 2:
        raise ConfigError("give MODEL and at least one SEQ")
    return paths[0], paths[1:], overrides


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.pipeline.adapt import adapt, load_adapt_config

    model, seqs, overrides = split_inputs(args.overrides)
    if args.labels:
        overrides = [*overrides, f"labels={args.labels}"]
    cfg = load_adapt_config(args.config, overrides)
    out = Path(args.out)
    check_out_dir(out, "adapt", args.force)
    if args.fresh and out.exists():
        shutil.rmtree(out / "train", ignore_errors=True)
        shutil.rmtree(out / "labels", ignore_errors=True)
        (out / "adapt.json").unlink(missing_ok=True)
    result = adapt(model, seqs, out, cfg, progress=not args.no_progress)
    b, a = result.record["before"], result.record["after"]
    print(f"adapted model written to {result.out} ({result.record['steps']} steps, "
          f"{result.record['train_seconds']:.0f} s); against the pseudo-labels: translation error "
          f"{b['trans_err_pct']:.1f} % -> {a['trans_err_pct']:.1f} %, forward ratio {b['forward_ratio']:.2f} -> "
          f"{a['forward_ratio']:.2f}, yaw error {b['yaw_err_deg']:.2f} -> {a['yaw_err_deg']:.2f} deg")  # fmt: skip
    return 0
