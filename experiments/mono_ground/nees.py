"""NEES of a run's visual edges against ground truth (edges.csv of `bevfg run`).

    python experiments/mono_ground/nees.py OUT_DIR [OUT_DIR ...]

Per ok edge: e = log(T_est⁻¹ T_gt) in (x, y, θ), NEES = eᵀ C⁻¹ e (3-DoF: ideal mean 3, median 2.37);
printed for consecutive edges and for all, with the share of edges inside the chi²(3) 95 % bound,
and the consecutive edges' step-length ratio to ground truth (10th, 50th, 90th percentile).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from bevfg.geometry import se2, se2_inverse, se2_log

CHI2_3_95 = 7.815


def edge_nees(path: Path) -> dict[str, np.ndarray]:
    """NEES (N,), consecutive flag (N,) and step ratios of the ok edges of one edges.csv."""
    nees, cons, ratio = [], [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["ok"] not in ("1", "True", "true") or not row.get("gt_x"):
                continue
            v = {k: float(row[k]) for k in ("x", "y", "theta", "gt_x", "gt_y", "gt_theta")}
            C = np.array([[float(row[f"cov_{a}{b}"] if f"cov_{a}{b}" in row else row[f"cov_{b}{a}"]) for b in "xyt"]
                          for a in "xyt"])  # fmt: skip
            e = se2_log(se2_inverse(se2(v["x"], v["y"], v["theta"])) @ se2(v["gt_x"], v["gt_y"], v["gt_theta"]))
            nees.append(float(e @ np.linalg.solve(C, e)))
            cons.append(int(row["j"]) - int(row["i"]) == 1)
            ratio.append(np.hypot(v["x"], v["y"]) / max(np.hypot(v["gt_x"], v["gt_y"]), 1e-9))
    return {"nees": np.array(nees), "cons": np.array(cons, bool), "ratio": np.array(ratio)}


def main(dirs: list[str]) -> None:
    print("run | edges | NEES mean (consecutive) | median | in 95 % | NEES mean (all) | step ratio p10/p50/p90")
    for d in dirs:
        r = edge_nees(Path(d) / "edges.csv")
        c = r["nees"][r["cons"]]
        p = np.percentile(r["ratio"][r["cons"]], [10, 50, 90])
        print(
            f"{Path(d).name} | {len(r['nees'])} | {c.mean():.2f} | {np.median(c):.2f} | "
            f"{np.mean(c < CHI2_3_95):.0%} | {r['nees'].mean():.2f} | {p[0]:.2f}/{p[1]:.2f}/{p[2]:.2f}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
