"""Forward-motion study: train each variant for the same wall-clock budget,
evaluate all of them and the no-image baselines on the simulator's test seeds.

    .venv/bin/python -m experiments.forward_motion.run --budget-min 55 --parallel 3 --out runs/study

Needs the simulator's train/val/test presets in data/sim (bevfg sim --preset train|val|test
--out data/sim). Rerunning resumes unfinished trainings and skips finished ones; the
table goes to OUT/study.md and OUT/study.json. With --shipped, the shipped models are
evaluated as the variants they were trained as (no training; the test worlds suffice, and
with no training sequences the constant-step baseline is left out):

    .venv/bin/python -m experiments.forward_motion.run --shipped --out runs/study_shipped
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

from bevfg.data import open_sequence
from experiments.forward_motion.study import (
    VARIANTS,
    evaluate_study,
    format_rows,
    link_shipped,
    train_variants,
    variant_checkpoint,
    write_results,
)

REPO = Path(__file__).resolve().parents[2]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/study")
    ap.add_argument(
        "--checkpoints",
        default="",
        help="with --eval-only: the study directory whose variants' checkpoints are evaluated (default: --out)",
    )
    ap.add_argument("--budget-min", type=float, default=55.0, help="training wall-clock budget per variant")
    ap.add_argument("--parallel", type=int, default=3, help="variants trained at once (1 thread each)")
    ap.add_argument("--variants", default=",".join(v.name for v in VARIANTS))
    ap.add_argument("--train", default="data/sim/sequences/[01]?", help="glob of training sequences (mean step)")
    ap.add_argument("--test", default="data/sim/sequences/3?", help="glob of held-out test sequences")
    ap.add_argument(
        "--cache-tag",
        default="",
        help="tag of the row caches when --test is not the study's test worlds (e.g. val: choices made on 20-23)",
    )
    ap.add_argument("--stride", type=int, default=3, help="frames between the frames of a step")
    ap.add_argument("--lengths", type=float, nargs="*", default=[25, 50, 75, 100, 150, 200])
    ap.add_argument("--eval-only", action="store_true", help="skip training (use existing final.ckpt files)")
    ap.add_argument(
        "--shipped",
        action="store_true",
        help="evaluate the shipped models (models/*/model.pt, linked into OUT/shipped/) as the variants they were "
        "trained as, with their test-time variants; implies --eval-only",
    )
    ap.add_argument(
        "--no-classical",
        action="store_true",
        help="skip the training-free ipm-level reference row (it needs the test worlds' three-axis imu.csv)",
    )
    args = ap.parse_args()
    out = Path(args.out)
    chosen = [v for v in VARIANTS if v.name in args.variants.split(",")]
    if args.shipped:
        finals = {v.name: variant_checkpoint(v, link_shipped(out / "shipped", REPO)) for v in chosen}
        finals = {k: f for k, f in finals.items() if f.exists()}
    elif args.eval_only:
        trained = Path(args.checkpoints or args.out)
        finals = {v.name: variant_checkpoint(v, trained) for v in chosen if variant_checkpoint(v, trained).exists()}
    else:
        finals = train_variants(chosen, out, args.budget_min, args.parallel)
    train_seqs = [open_sequence(p) for p in sorted(glob.glob(args.train))]
    test_seqs = [open_sequence(p) for p in sorted(glob.glob(args.test))]
    lifted = {v.name: v.attitude for v in chosen}
    changes = {v.name: v.net_overrides for v in chosen if v.net_overrides}
    post = {v.name: v.test_time() for v in chosen if v.test_time()}
    rows = evaluate_study(
        finals, train_seqs, test_seqs, args.stride, args.lengths, attitude=lifted, net_overrides=changes,
        classical=not args.no_classical, post=post, cache_tag=args.cache_tag,
    )  # fmt: skip
    variants = {v.name: {"config": v.config, "overrides": v.overrides, "note": v.note, "attitude": v.attitude,
                         "checkpoint_of": v.checkpoint_of, "net_overrides": v.net_overrides,
                         **v.test_time()}
                for v in chosen}  # fmt: skip
    meta = {"stride": args.stride, "test": [str(s.root) for s in test_seqs], "budget_min": args.budget_min}
    meta["variants"] = variants
    path = write_results(rows, out, meta)
    print(format_rows(rows))
    print(f"written: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
