"""Train the BEV-DWPVO front end.

CONFIG is a training config (configs/train/NAME.yaml, or a bare NAME); any value can be
overridden as key=value, e.g. `bevfg train bevdwpvo-cpu_stage1 optim.max_steps=200 out=runs/try`.
The run directory (`out`) receives config.yaml, network.yaml, log.csv, val.csv,
last.ckpt (every `checkpoint_every` steps) and final.ckpt. Rerunning the same command
resumes exactly from last.ckpt (use --fresh to start over). Under torchrun the same
command trains with DistributedDataParallel.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

from bevfg.errors import ConfigError, MissingFileError

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "train"


def resolve_train_config(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise MissingFileError(p, "training config")
        return p
    p = CONFIG_DIR / f"{name}.yaml"
    if not p.is_file():
        choices = ", ".join(sorted(q.stem for q in CONFIG_DIR.glob("*.yaml")))
        raise MissingFileError(p, f"training config (known names: {choices})")
    return p


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="training config: a YAML path or a name in configs/train/")
    parser.add_argument("--config", dest="config_flag", metavar="CONFIG", help="the same as the CONFIG argument")
    parser.add_argument("overrides", nargs="*", help="key=value overrides (dotted keys for sections)")
    parser.add_argument("--fresh", action="store_true", help="delete the run directory's checkpoints and start over")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true", help="train into a run directory that holds other files")


def _config_name(args: argparse.Namespace) -> str:
    """CONFIG or --config (one of them). A CONFIG of the form key=value is an override: --config gave the config."""
    if args.config and "=" in args.config and args.config_flag:
        args.overrides.insert(0, args.config)
        args.config = None
    if bool(args.config) == bool(args.config_flag):
        raise ConfigError("give the training config once: as CONFIG or as --config CONFIG")
    return args.config or args.config_flag


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from network.train import train
    from network.train_config import load_train_config

    name = _config_name(args)
    cfg = load_train_config(resolve_train_config(name), args.overrides)
    out = Path(cfg.out)
    check_out_dir(out, "train", args.force)
    if args.fresh and out.exists():
        for name in ("last.ckpt", "final.ckpt", "log.csv", "val.csv", "real_val.csv"):
            (out / name).unlink(missing_ok=True)
        shutil.rmtree(out / "export", ignore_errors=True)
    final = train(cfg, resume=True, progress=not args.no_progress)
    if os.environ.get("RANK", "0") == "0":  # under torchrun every rank returns here; one says it
        print(f"final checkpoint: {final}")
    return 0
