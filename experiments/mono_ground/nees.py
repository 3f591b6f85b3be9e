"""NEES of a run's visual edges against ground truth (edges.csv of `bevfg run`).

    python experiments/mono_ground/nees.py OUT_DIR [OUT_DIR ...] [--scale-floor F --run-floor F0]

Per ok edge that reached the graph (not rejected by the pipeline's skip-edge guard, column
``guard`` 2; with the covariance the graph got, inflated where the guard inflated it):
e = log(T_est⁻¹ T_gt) in (x, y, θ), NEES = eᵀ C⁻¹ e (3-DoF: ideal mean 3, median 2.37); printed
for consecutive edges and for all, with the share of edges inside the chi²(3) 95 % bound, and the
consecutive edges' step-length ratio to ground truth (10th, 50th, 90th percentile).

``--scale-floor F`` recomputes the NEES as if mono-ground's ``cov_scale_floor`` (relative sigma of
the scale, added in quadrature to the edges' covariance) were F instead of the run's ``--run-floor``
(default: the front end's default ``cov_scale_floor``): the floor adds ``(F² - F0²) |t|² u uᵀ``
along the edge's translation direction u. The raw chain does not depend on it.
"""

from __future__ import annotations

import csv
import inspect
import sys
from pathlib import Path

import numpy as np

from bevfg.frontends.mono_ground import MonoGroundFrontEnd
from bevfg.geometry import se2, se2_inverse, se2_log

CHI2_3_95 = 7.815


def edge_errors(path: Path) -> dict[str, np.ndarray]:
    """The ok edges of one edges.csv that reached the graph: errors e (N, 3) = log(T_est⁻¹ T_gt),
    stated covariances C (N, 3, 3), translations t (N, 2), headings theta (N,), consecutive flags
    (N,) and step-length ratios to the truth (N,)."""
    err, covs, tr, th, cons, ratio = [], [], [], [], [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["ok"] not in ("1", "True", "true") or not row.get("gt_x"):
                continue
            if row.get("guard") == "2":  # rejected against its chain: never reached the graph
                continue
            v = {k: float(row[k]) for k in ("x", "y", "theta", "gt_x", "gt_y", "gt_theta")}
            covs.append([[float(row[f"cov_{a}{b}"] if f"cov_{a}{b}" in row else row[f"cov_{b}{a}"]) for b in "xyt"]
                         for a in "xyt"])  # fmt: skip
            err.append(se2_log(se2_inverse(se2(v["x"], v["y"], v["theta"])) @ se2(v["gt_x"], v["gt_y"], v["gt_theta"])))
            tr.append((v["x"], v["y"]))
            th.append(v["theta"])
            cons.append(int(row["j"]) - int(row["i"]) == 1)
            ratio.append(np.hypot(v["x"], v["y"]) / max(np.hypot(v["gt_x"], v["gt_y"]), 1e-9))
    return {
        "e": np.array(err).reshape(-1, 3),
        "C": np.array(covs).reshape(-1, 3, 3),
        "t": np.array(tr).reshape(-1, 2),
        "theta": np.array(th),
        "cons": np.array(cons, bool),
        "ratio": np.array(ratio),
    }


def nees_of(e: np.ndarray, C: np.ndarray) -> np.ndarray:
    """NEES (N,) of errors (N, 3) under covariances (N, 3, 3)."""
    return np.einsum("ni,ni->n", e, np.linalg.solve(C, e[..., None])[..., 0])


def edge_nees(path: Path, extra_floor2: float = 0.0) -> dict[str, np.ndarray]:
    """NEES (N,), consecutive flag (N,) and step ratios of the ok edges of one edges.csv.

    ``extra_floor2``: F² - F0², the change of the squared relative scale floor (see the module doc).
    """
    r = edge_errors(path)
    C = r["C"].copy()
    C[:, :2, :2] += extra_floor2 * np.einsum("ni,nj->nij", r["t"], r["t"])
    return {"nees": nees_of(r["e"], C), "cons": r["cons"], "ratio": r["ratio"]}


def main(argv: list[str]) -> None:
    floor = run_floor = None
    if "--scale-floor" in argv:
        i = argv.index("--scale-floor")
        floor = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    run_floor = inspect.signature(MonoGroundFrontEnd).parameters["cov_scale_floor"].default
    if "--run-floor" in argv:
        i = argv.index("--run-floor")
        run_floor = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    extra = 0.0 if floor is None else floor**2 - run_floor**2
    dirs = argv
    print("run | edges | NEES mean (consecutive) | median | in 95 % | NEES mean (all) | step ratio p10/p50/p90")
    for d in dirs:
        r = edge_nees(Path(d) / "edges.csv", extra)
        c = r["nees"][r["cons"]]
        p = np.percentile(r["ratio"][r["cons"]], [10, 50, 90])
        print(
            f"{Path(d).name} | {len(r['nees'])} | {c.mean():.2f} | {np.median(c):.2f} | "
            f"{np.mean(c < CHI2_3_95):.0%} | {r['nees'].mean():.2f} | {p[0]:.2f}/{p[1]:.2f}/{p[2]:.2f}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
