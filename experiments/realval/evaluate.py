"""Score model directories on the real clips (``bevfg run --frontend bev-dwpvo``) and the simulator's test worlds.

    .venv/bin/python -m experiments.realval.evaluate real --models shipped=models/bevdwpvo-cpu mine=models/mine \\
        --clips data/kitti06_snippet data/kitti07_snippet data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync \\
        --out runs/realval_eval
    .venv/bin/python -m experiments.realval.evaluate sim --models shipped=models/bevdwpvo-cpu mine=models/mine \\
        --test 'data/sim/sequences/3?' --out runs/realval_eval

``real``: one ``bevfg run CLIP --frontend bev-dwpvo --model DIR --stride S --out OUT/real/NAME/CLIP`` per
model and clip (``--stride``, default 3: the shipped models' recommended stride, so edges 3, 6, 9 frames
apart; skipped when its metrics.json exists), then per clip the raw chain's RTE (KITTI devkit, 3-D),
path ratio and heading error from metrics.json, and per frame gap of the run's edges (edges.csv)
the forward-scale ratio Σ x / Σ gt_x; the table goes to OUT/real_NAMES.md and OUT/real_NAMES.json.
``sim``: the forward-motion study's held-out rows (:func:`experiments.forward_motion.study.evaluate_study`:
per-step translation and yaw error, RTE, RRE, D_scale of the raw chain of steps ``--stride``
frames apart) of each model's model.pt, linked into OUT/sim/NAME/ so the row caches stay out of
the model directories; the table goes to OUT/sim_NAMES.md and OUT/sim_NAMES.json.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def gap_scales(edges_csv: Path, reach_m: float = float("inf")) -> dict[int, float]:
    """Forward-scale ratio Σ x / Σ gt_x of the run's edges per frame gap ``j - i`` (edges whose true
    travel |gt_x, gt_y| is at most ``reach_m``; gaps without such edges are left out)."""
    with open(edges_csv) as f:
        rows = [
            r for r in csv.DictReader(f) if r["ok"] == "1" and np.hypot(float(r["gt_x"]), float(r["gt_y"])) <= reach_m
        ]
    out = {}
    for g in sorted({int(r["j"]) - int(r["i"]) for r in rows}):
        sel = [r for r in rows if int(r["j"]) - int(r["i"]) == g]
        gt = sum(float(r["gt_x"]) for r in sel)
        out[g] = sum(float(r["x"]) for r in sel) / gt if abs(gt) > 1e-6 else float("nan")
    return out


def run_real(models: dict[str, str], clips: list[str], out: Path, threads: int, stride: int) -> list[dict]:
    rows = []
    for name, model in models.items():
        for clip in clips:
            run_dir = out / "real" / name / Path(clip).name
            if not (run_dir / "metrics.json").is_file():
                cmd = [sys.executable, "-m", "bevfg", "run", clip, "--frontend", "bev-dwpvo", "--model", model,
                       "--stride", str(stride), "--out", str(run_dir), "--force"]  # fmt: skip
                env = {**os.environ, "OMP_NUM_THREADS": str(threads), "PYTHONPATH": str(REPO)}
                subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
            m = json.loads((run_dir / "metrics.json").read_text())
            raw = m["metrics"]["raw"]["row"]
            reach = float(m["run"]["frontend"].get("max_baseline_m") or "inf")
            rows.append({
                "model": name, "clip": Path(clip).name, "rte_pct": raw["rte_pct"], "path_ratio": raw["path_ratio"],
                "heading_err_deg": raw["heading_err_deg"], "gap_scale": gap_scales(run_dir / "edges.csv"),
                "gap_scale_reach": gap_scales(run_dir / "edges.csv", reach), "reach_m": reach,
            })  # fmt: skip
    return rows


def format_real(rows: list[dict]) -> str:
    """Per model and clip: the scale ratio per gap over all edges and over those within the model's reach."""
    gaps = sorted({g for r in rows for g in r["gap_scale"]})
    head = ["model", "clip", "scale per gap " + "/".join(map(str, gaps)), "in reach", "raw RTE %", "path ratio",
            "heading err °"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        sc = ["/".join(f"{d[g]:.2f}" if g in d else "–" for g in gaps) for d in (r["gap_scale"], r["gap_scale_reach"])]
        vals = [f"{r['rte_pct']:.1f}", f"{r['path_ratio']:.2f}", f"{r['heading_err_deg']:+.1f}"]
        lines.append("| " + " | ".join([r["model"], r["clip"], *sc, *vals]) + " |")
    return "\n".join(lines) + "\n"


def run_sim(models: dict[str, str], test: str, out: Path, stride: int) -> list[dict]:
    from bevfg.data import open_sequence
    from experiments.forward_motion.study import evaluate_study

    finals = {}
    for name, model in models.items():
        src = Path(model) / "model.pt" if Path(model).is_dir() else Path(model)
        link = out / "sim" / name / "model.pt"
        link.parent.mkdir(parents=True, exist_ok=True)
        if not link.exists():
            link.symlink_to(src.resolve())
        finals[name] = link
    seqs = [open_sequence(d) for d in sorted(glob.glob(test))]
    rows = evaluate_study(finals, [], seqs, stride, [25, 50, 75, 100, 150, 200])
    return [r for r in rows if r["variant"] in models]


def format_sim(rows: list[dict]) -> str:
    head = "| model | step translation error % | step yaw error ° | RTE % | RRE °/100 m | D_scale |\n"
    head += "|---|---|---|---|---|---|\n"
    return head + "".join(
        f"| {r['variant']} | {r['step_trans_err_pct']:.1f} | {r['step_yaw_err_deg']:.2f} | {r['rte_pct']:.2f} | "
        f"{r['rre_deg_per_100m']:.2f} | {r['d_scale']:.3f} |\n"
        for r in rows
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("real", "sim"))
    ap.add_argument("--models", nargs="+", required=True, help="NAME=MODEL_DIR (or NAME=checkpoint for sim)")
    ap.add_argument("--clips", nargs="*", default=[])
    ap.add_argument("--test", default="data/sim/sequences/3?")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="runs/realval_eval")
    args = ap.parse_args()
    models = dict(m.split("=", 1) for m in args.models)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "real":
        rows = run_real(models, args.clips, out, args.threads, args.stride)
        text = format_real(rows)
    else:
        import torch

        torch.set_num_threads(args.threads)
        rows = run_sim(models, args.test, out, args.stride)
        text = format_sim(rows)
    tag = f"{args.what}_{'_'.join(models)}"
    (out / f"{tag}.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
    (out / f"{tag}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
