"""The cross-drive table of `bevfg adapt`: per-gap forward-scale ratio, raw RTE, path ratio and
heading error of `bevfg run` outputs (their edges.csv and metrics.json).

    python -m experiments.adapt.table RUNS_DIR [--out TABLE.md]

RUNS_DIR holds one `bevfg run` output per (model, clip), named MODEL_CLIP (e.g. shipped_k06).
The forward-scale ratio of a gap is ``sum x / sum gt_x`` over the run's ok edges of that gap
(frames j - i): what the front end said against the true forward motion, the graph not involved.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def forward_ratios(edges_csv: Path) -> dict[int, tuple[float, int]]:
    """gap -> (sum x / sum gt_x, number of ok edges) of a run's edges.csv."""
    rows = list(csv.DictReader(open(edges_csv)))
    out = {}
    for gap in sorted({int(r["j"]) - int(r["i"]) for r in rows}):
        sel = [r for r in rows if int(r["j"]) - int(r["i"]) == gap and r["ok"] == "1" and r["gt_x"] != "nan"]
        if sel:
            x, gx = (np.array([float(r[k]) for r in sel]) for k in ("x", "gt_x"))
            out[gap] = (float(x.sum() / gx.sum()), len(sel))
    return out


def run_row(run: Path) -> dict:
    """One table row of a `bevfg run` output directory."""
    m = json.loads((run / "metrics.json").read_text())
    raw = m["metrics"]["raw"]["row"]
    return {
        "run": run.name,
        "rte_pct": raw["rte_pct"],
        "path_ratio": raw["path_ratio"],
        "heading_err_deg": raw["heading_err_deg"],
        "gaps": forward_ratios(run / "edges.csv"),
        "edges_rejected": m["run"].get("skip_edges_rejected"),
    }


def format_table(rows: list[dict]) -> str:
    lines = [
        "| run | forward ratio per gap (frames: ratio, edges) | raw RTE % | path ratio | heading err ° |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        gaps = ", ".join(f"{g}: {v:.2f} ({n})" for g, (v, n) in r["gaps"].items())
        lines.append(
            f"| {r['run']} | {gaps} | {r['rte_pct']:.1f} | {r['path_ratio']:.3f} | {r['heading_err_deg']:+.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    rows = [run_row(d) for d in sorted(args.runs.iterdir()) if (d / "metrics.json").is_file()]
    text = format_table(rows)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
