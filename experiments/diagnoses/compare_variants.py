"""Paired comparison of two variants of a `bevfg batch` run, world by world.

    .venv/bin/python -m experiments.diagnoses.compare_variants runs/sim_default_choice/summary.json \
        levelled ground levelled+wheel+gyro ground+wheel+gyro

Pairs are given as A B [A B ...]; for each pair, trajectory (raw, smoothed, batch) and metric
(RTE %, RRE deg/100 m, ATE SE3 rmse m, D_scale) the table gives both variants' means and
medians over the sequences both finished and on how many of them B is below A. A batch's
means (summary.txt) hide whether one variant is better on most worlds or on a few by much.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

METRICS = {"rte_pct": "RTE %", "rre_deg_per_100m": "RRE °/100 m", "ate_se3_rmse_m": "ATE SE3 m", "d_scale": "D_scale"}


def paired_rows(jobs: dict, a: str, b: str, trajectories=("raw", "smoothed", "batch")) -> list[dict]:
    """One row per (trajectory, metric) for variants ``a`` and ``b`` over their common sequences."""

    def done(v):
        return {k.split("/", 1)[1]: j for k, j in jobs.items() if k.split("/", 1)[0] == v and j.get("status") == "done"}

    ja, jb = done(a), done(b)
    seqs = sorted(set(ja) & set(jb))
    if not seqs:
        raise SystemExit(f"no sequence finished by both {a!r} and {b!r}")
    rows = []
    for traj in trajectories:
        if any(traj not in ja[s]["metrics"] or traj not in jb[s]["metrics"] for s in seqs):
            continue
        for key, label in METRICS.items():
            A = np.array([ja[s]["metrics"][traj][key] for s in seqs], dtype=float)
            B = np.array([jb[s]["metrics"][traj][key] for s in seqs], dtype=float)
            rows.append(
                {
                    "a": a,
                    "b": b,
                    "trajectory": traj,
                    "metric": label,
                    "n": len(seqs),
                    "mean_a": A.mean(),
                    "mean_b": B.mean(),
                    "median_a": np.median(A),
                    "median_b": np.median(B),
                    "b_better": int((B < A).sum()),
                }
            )
    return rows


def format_rows(rows: list[dict]) -> str:
    lines = [
        "| A | B | trajectory | metric | mean A | mean B | median A | median B | B lower on |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['a']} | {r['b']} | {r['trajectory']} | {r['metric']} | {r['mean_a']:.3g} | {r['mean_b']:.3g} | "
            f"{r['median_a']:.3g} | {r['median_b']:.3g} | {r['b_better']}/{r['n']} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("summary", help="a batch run's summary.json")
    ap.add_argument("pairs", nargs="+", help="variant names, A B [A B ...]")
    ap.add_argument(
        "--sequences", default="", help="only sequences whose name starts with one of these (comma-separated)"
    )
    args = ap.parse_args(argv)
    if len(args.pairs) % 2:
        ap.error("variants come in pairs: A B [A B ...]")
    jobs = json.loads(Path(args.summary).read_text())["jobs"]
    if args.sequences:
        keep = tuple(args.sequences.split(","))
        jobs = {k: j for k, j in jobs.items() if k.split("/", 1)[1].startswith(keep)}
    rows = []
    for a, b in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        rows += paired_rows(jobs, a, b)
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
