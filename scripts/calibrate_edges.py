"""Fit a front end's edge-covariance shape on validation runs and write it into the model card.

The last step of a shipped model's calibration, after ``scripts/finalize_model.py`` (which fits
the network's covariance scale and gap factors): run the front end over the validation worlds
with the model as packaged, then fit, per frame gap, a factor on each axis's standard deviation
and the errors' correlations (``network.calibrate.fit_edge_shape``) on the edges the graph uses::

    bevfg sim --preset val --out data/sim   # the validation worlds 20-23 (seeds 2000-2003)
    for s in 20 21 22 23; do bevfg run data/sim/sequences/$s --out runs/val/$s --no-plots; done
    .venv/bin/python scripts/calibrate_edges.py --model models/bevdwpvo-cpu-level \\
        --frontend bev-dwpvo-ground --no-correlations runs/val/2?

The runs must carry the ground truth (``gt_x, gt_y, gt_theta`` in ``edges.csv``: simulator
worlds) and have been made by ``--frontend`` with the card's covariance before any edge shape
of that front end (the fit undoes its gap factors; ``--replace`` refits a card that has one,
from runs made before it). Writes ``calibration.edge_shape[FRONTEND]`` of
``MODEL/model_card.json``: the fit, the validation NEES per gap before and after, the runs.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import yaml

from bevfg.errors import BevfgError, InputFileError, require_file
from bevfg.geometry import se2
from bevfg.io import atomic_write_text
from network.calibrate import consistency, edge_shape_covariance, fit_edge_shape, gap_factor, local_errors, nees

_COV = ("cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt")
_COLUMNS = ("i", "j", "x", "y", "theta", *_COV, "ok", "gt_x", "gt_y", "gt_theta")


def read_run_edges(run: Path) -> dict[str, np.ndarray]:
    """The ok edges with a ground truth of a run's ``edges.csv``: T, T_gt, cov (P, 3, 3), gap (P,)."""
    path = require_file(run / "edges.csv", "edges.csv of a bevfg run")
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in _COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputFileError(path, f"header lacks column(s) {', '.join(missing)} (a run with ground truth?)", 1)
        try:
            a = np.array([[float(r[c]) for c in _COLUMNS] for r in reader], dtype=np.float64).reshape(-1, len(_COLUMNS))
        except ValueError as e:
            raise InputFileError(path, f"bad value ({e})", reader.line_num) from None
    col = {c: a[:, k] for k, c in enumerate(_COLUMNS)}
    keep = (col["ok"] > 0) & np.isfinite(col["gt_x"]) & np.isfinite(col["cov_xx"])
    col = {c: v[keep] for c, v in col.items()}
    xx, xy, xt, yy, yt, tt = (col[c] for c in _COV)
    cov = np.stack([np.stack([xx, xy, xt], -1), np.stack([xy, yy, yt], -1), np.stack([xt, yt, tt], -1)], -2)
    return {
        "T": se2(col["x"], col["y"], col["theta"]),
        "T_gt": se2(col["gt_x"], col["gt_y"], col["gt_theta"]),
        "cov": cov,
        "gap": (col["j"] - col["i"]).astype(int),
    }


def _run_frontend(run: Path) -> str:
    cfg = yaml.safe_load(require_file(run / "config.yaml", "config.yaml of a bevfg run").read_text(encoding="utf-8"))
    try:
        return str(cfg["options"]["frontend"])
    except (KeyError, TypeError):
        raise InputFileError(run / "config.yaml", "no options.frontend") from None


def by_gap(v: np.ndarray, gap: np.ndarray) -> dict[str, dict]:
    """NEES consistency (:func:`network.calibrate.consistency`) of values (P,) per frame gap (P,)."""
    return {str(int(g)): consistency(v[gap == g]).to_dict() for g in np.unique(gap)}


def calibrate(runs: list[Path], card: dict, correlations: bool = True) -> dict:
    """The card's ``calibration.edge_shape`` entry of the runs' front end, fit on their edges."""
    e = [read_run_edges(r) for r in runs]
    T, T_gt, cov = (np.concatenate([x[k] for x in e]) for k in ("T", "T_gt", "cov"))
    gap = np.concatenate([x["gap"] for x in e])
    gf = card.get("calibration", {}).get("gap_factors")
    f = np.array([gap_factor(gf["gaps"], gf["factors"], g) for g in gap]) if gf else np.ones(len(gap))
    xi = local_errors(T_gt, T)
    shape = fit_edge_shape(xi, cov / f[:, None, None], gap, correlations)
    shaped = np.stack([edge_shape_covariance(c / fk, g, shape) for c, fk, g in zip(cov, f, gap, strict=True)])
    shape["val_by_gap"] = {"before": by_gap(nees(T_gt, T, cov), gap), "after": by_gap(nees(T_gt, T, shaped), gap)}
    shape["fit_on"] = [str(r) for r in runs]
    return shape


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run directories of bevfg run on validation worlds")
    ap.add_argument("--model", required=True, help="model directory (its model_card.json is updated)")
    ap.add_argument("--frontend", required=True, help="the front end the runs used, e.g. bev-dwpvo-ground")
    ap.add_argument("--replace", action="store_true", help="refit a card that has this front end's shape")
    ap.add_argument("--fit-on", help="what the runs are, recorded in the card (default: their paths)")
    ap.add_argument("--no-correlations", action="store_true", help="a diagonal shape (the correlations measured only)")
    args = ap.parse_args(argv)
    card_path = require_file(Path(args.model) / "model_card.json", "model card")
    card = json.loads(card_path.read_text(encoding="utf-8"))
    runs = [Path(r) for r in args.runs]
    for r in runs:
        if _run_frontend(r) != args.frontend:
            raise BevfgError(f"{r}: made by front end {_run_frontend(r)!r}, not {args.frontend!r}")
    if frontend_shape := card.get("calibration", {}).get("edge_shape", {}).get(args.frontend):
        if not args.replace:
            raise BevfgError(
                f"{card_path}: has an edge shape for {args.frontend} (fit on {frontend_shape.get('fit_on')}); "
                "give --replace with runs made before it"
            )
    shape = calibrate(runs, card, not args.no_correlations)
    if args.fit_on:
        shape["fit_on"] = args.fit_on
    card.setdefault("calibration", {}).setdefault("edge_shape", {})[args.frontend] = shape
    atomic_write_text(card_path, json.dumps(card, indent=2) + "\n")
    print(json.dumps(shape, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
