"""Turn a finished training run into the shipped model directory.

    .venv/bin/python scripts/finalize_model.py --run runs/study/cpu --out models/bevdwpvo-cpu

1. fits the covariance scale on the validation pairs (network/calibrate.py), then one
   factor per frame gap (stride x 1..--gaps: the graph's skip edges; pairs within the
   training pairs' max_m, as the pipeline matches no further) on validation sequences;
2. checks NEES and 95 % coverage on held-out test pairs (stride --stride, consecutive, and
   per gap with the gap factors);
3. packages model.pt + ONNX + model_card.json (network/package.py) with the calibration,
   the recommended stride and, when OUT of the study exists, its held-out rows;
4. draws the training curves of every run given with --curves into docs/img/.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bevfg.config import to_dict
from bevfg.data import open_sequence
from network.calibrate import consistency, fit_scale, nees, pair_predictions
from network.checkpoint import load_checkpoint, model_from_checkpoint
from network.dataset import FrameStore
from network.package import package_model
from network.pairs import build_pools, pair_targets, sample_epoch
from network.train_config import load_train_config


def _pairs_of(seqs, stride):
    rows = [(s, k, k + stride) for s, seq in enumerate(seqs) for k in range(0, len(seq) - stride, stride)]
    return np.array(rows, dtype=np.int64)


def _gap_pairs(seqs, gap, step, max_m, cap=240):
    """Pairs (seq, k, k + gap) every ``step`` frames whose true distance is within max_m (at most ``cap``)."""
    rows = [
        (s, k, k + gap)
        for s, seq in enumerate(seqs)
        for k in range(0, len(seq) - gap, step)
        if np.hypot(*pair_targets(seq.gt_se2, np.array([[k, k + gap]]))[0, :2, 2]) <= max_m
    ]
    rows = np.array(rows, dtype=np.int64).reshape(-1, 3)
    if len(rows) > cap:
        rows = rows[np.linspace(0, len(rows) - 1, cap).round().astype(int)]
    return rows


def _nees_of(model, store, seqs, rows):
    gt = np.concatenate([pair_targets(seqs[s].gt_se2, np.array([[i, j]])) for s, i, j in rows])
    T, C = pair_predictions(model, store, rows)
    return nees(gt, T, C)


def plot_curves(runs: list[Path], path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    ax_l, ax_v = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for run in runs:
        with open(run / "log.csv") as f:
            rows = list(csv.DictReader(f))
        step = np.array([float(r["step"]) for r in rows])
        loss = np.array([float(r["loss"]) for r in rows])
        k = max(1, len(loss) // 30)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax_l.plot(step[k - 1 :], smooth, label=run.name)
        if (run / "val.csv").exists():
            with open(run / "val.csv") as f:
                val = list(csv.DictReader(f))
            ax_v.plot(
                [float(r["step"]) for r in val], [float(r["val_trans_err_pct"]) for r in val], "o-", label=run.name
            )
    ax_l.set_xlabel("optimiser step")
    ax_l.set_ylabel("training loss (|dx|+|dy|+10|dtheta|), moving mean")
    ax_l.set_yscale("log")
    ax_v.set_xlabel("optimiser step")
    ax_v.set_ylabel("validation translation error, % of pair distance")
    for ax in (ax_l, ax_v):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", default="runs/study/cpu")
    ap.add_argument("--out", default="models/bevdwpvo-cpu")
    ap.add_argument("--test", default="data/sim/sequences/3?")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--curves-png", default="docs/img/training_curves.png")
    ap.add_argument("--no-onnx", action="store_true", help="package model.pt only (torch backend)")
    ap.add_argument("--gaps", type=int, default=3, help="calibrate frame gaps stride x 1..GAPS (0: none)")
    ap.add_argument("--checkpoint", default="final.ckpt", help="checkpoint of the run to ship (e.g. last.ckpt)")
    ap.add_argument("--study", default="runs/study/study.json")
    ap.add_argument(
        "--net-override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="network config change kept by the shipped model (weights unchanged), e.g. pitch_ridge=1000",
    )
    ap.add_argument("--curves", nargs="*", default=["runs/study/cpu", "runs/study/cpu_ukvw", "runs/study/cpu_noprior"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    run = Path(args.run)
    ckpt_path = run / args.checkpoint
    ckpt = load_checkpoint(ckpt_path)
    model, _ = model_from_checkpoint(ckpt_path, net_overrides=args.net_override)
    tcfg = load_train_config(run / "config.yaml")

    # 1. Fit the covariance scale on validation pairs (the training run's held-out pairs).
    from network.dataset import open_training_sequences

    val_seqs = open_training_sequences(tcfg.data.val, "data.val")
    val_store = FrameStore(val_seqs, model.cfg, camera=model.camera)
    pools = [build_pools(s.gt_se2, tcfg.data.pairs) for s in val_seqs]
    val_rows = sample_epoch(pools, 256, tcfg.data.pairs, tcfg.seed + 7919, 0)
    val_gt = np.concatenate([pair_targets(val_seqs[s].gt_se2, np.array([[i, j]])) for s, i, j in val_rows])
    T, C = pair_predictions(model, val_store, val_rows)
    v_val = nees(val_gt, T, C)
    scale = fit_scale(v_val)
    cfg = replace(model.cfg, cov_scale=model.cfg.cov_scale * scale)
    ckpt["network_config"] = to_dict(cfg)
    calibrated = run / "calibrated.ckpt"
    torch.save(ckpt, calibrated)

    model2, _ = model_from_checkpoint(calibrated)
    # 1b. One more factor per frame gap, on the validation sequences.
    max_m = tcfg.data.pairs.max_m
    gaps = [args.stride * m for m in range(1, args.gaps + 1)]
    val_store2 = FrameStore(val_seqs, model2.cfg, camera=model2.camera)
    factors = [
        fit_scale(_nees_of(model2, val_store2, val_seqs, _gap_pairs(val_seqs, g, args.stride, max_m))) for g in gaps
    ]

    # 2. Held-out consistency on the test sequences' consecutive pairs at the stride, and per gap.
    test_seqs = [open_sequence(p) for p in sorted(glob.glob(args.test))]
    test_store = FrameStore(test_seqs, model2.cfg, camera=model2.camera)
    test_c = consistency(_nees_of(model2, test_store, test_seqs, _pairs_of(test_seqs, args.stride)))
    by_gap = {}
    for g, f in zip(gaps, factors, strict=True):
        v = _nees_of(model2, test_store, test_seqs, _gap_pairs(test_seqs, g, args.stride, max_m))
        by_gap[str(g)] = {"before": consistency(v).to_dict(), "after": consistency(v / f).to_dict()}
    calib = {
        "cov_scale_fit": scale,
        "val_before": consistency(v_val).to_dict(),
        "val_after": consistency(v_val / scale).to_dict(),
        "test_after": test_c.to_dict(),
        "test_pairs": f"{args.test} consecutive pairs at stride {args.stride}",
    }
    if gaps:
        calib["gap_factors"] = {"gaps": gaps, "factors": factors, "max_m": max_m}
        calib["test_by_gap"] = by_gap
    print(json.dumps(calib, indent=2))

    # 3. Package.
    extra = {"recommended_stride": args.stride, "calibration": calib}
    study = Path(args.study)
    if study.exists():
        data = json.loads(study.read_text())
        extra["heldout_study"] = {"meta": data["meta"], "rows": data["rows"]}
    out = package_model(calibrated, args.out, extra_card=extra, onnx=not args.no_onnx)
    print(f"packaged {out}")

    # 4. Curves.
    runs = [Path(r) for r in args.curves if (Path(r) / "log.csv").exists()]
    if runs:
        print(plot_curves(runs, Path(args.curves_png)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
