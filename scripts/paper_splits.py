"""Batch evaluation on the paper's test splits (or the simulator's test seeds), one command each.

    .venv/bin/python scripts/paper_splits.py kitti  /data/kitti/dataset   --out runs/kitti_test
    .venv/bin/python scripts/paper_splits.py nclt   /data/nclt            --out runs/nclt_test
    .venv/bin/python scripts/paper_splits.py oxford /data/oxford_radar    --out runs/oxford_test
    .venv/bin/python scripts/paper_splits.py sim    data/sim              --out runs/sim_test

Each split lists the paper's evaluation sequences (KITTI 09-10, trained on 00-08; NCLT
2012-02-02, 2012-02-19, 2012-03-17, 2012-08-20; Oxford 2019-01-11-12-26-55,
2019-01-15-13-06-37, 2019-01-16-14-15-33, 2019-01-17-12-48-25) under ROOT in the layout
its reader expects (docs/data.md), runs them through `bevfg batch` (resumable) with the
given front end, model and graph, and prints the paper-style table (per sequence and mean).
Extra arguments after `--` go to every run as options, e.g. `-- stride=2 wheel=auto`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bevfg.config import from_dict
from bevfg.errors import ConfigError
from bevfg.pipeline.batch import BatchJob, run_batch
from bevfg.pipeline.run import RunOptions

SPLITS = {
    "kitti": ["sequences/09", "sequences/10"],
    "nclt": ["2012-02-02", "2012-02-19", "2012-03-17", "2012-08-20"],
    "oxford": ["2019-01-11-12-26-55", "2019-01-15-13-06-37", "2019-01-16-14-15-33", "2019-01-17-12-48-25"],
    "sim": ["sequences/30", "sequences/31", "sequences/32", "sequences/33"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("split", choices=sorted(SPLITS))
    ap.add_argument("root", help="dataset root")
    ap.add_argument("--out", required=True)
    ap.add_argument("--frontend", default="bev-dwpvo")
    ap.add_argument("--model", default="")
    ap.add_argument("--graph", default="default")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("options", nargs="*", help="RunOptions as key=value (e.g. stride=2 wheel=auto)")
    args = ap.parse_args()
    root = Path(args.root)
    missing = [s for s in SPLITS[args.split] if not (root / s).is_dir()]
    if missing:
        raise SystemExit(f"{args.split}: missing under {root}: {', '.join(missing)} (see docs/data.md for layouts)")
    import yaml

    kv = {k: yaml.safe_load(v) for k, v in (o.split("=", 1) for o in args.options)}
    try:
        opts = from_dict(RunOptions, {"frontend": args.frontend, "model": args.model, "graph": args.graph, **kv})
    except ConfigError as e:
        raise SystemExit(str(e)) from None
    jobs = [BatchJob(args.split, str(root / s), Path(s).name, opts) for s in SPLITS[args.split]]
    table, _ = run_batch(jobs, args.out, workers=args.workers)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
