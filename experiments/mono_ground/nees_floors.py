"""Consecutive-edge NEES of mono-ground runs as if its covariance floors were others.

    python -m experiments.mono_ground.nees_floors RUN [RUN ...]

For each run directory (edges.csv with ground truth) and each setting of a grid of the relative
scale floor F (``cov_scale_floor``), the x/y floor and the heading floor (``cov_floor``) and a
heading sigma proportional to the step's rotation k|θ|, the covariance of every consecutive
edge is recomputed from the stated one,

    C' = C + (F² - F0²) t tᵀ (x, y block) + diag(xy² - xy0², xy² - xy0², th² - th0² + (k θ)²),

F0, xy0, th0 the front end's defaults, and the mean NEES per run printed, the settings sorted by
the spread of the runs' means. The raw chain does not depend on the floors.
"""

from __future__ import annotations

import inspect
import itertools
import sys
from pathlib import Path

import numpy as np

from bevfg.frontends.mono_ground import MonoGroundFrontEnd
from experiments.mono_ground.nees import edge_errors, nees_of

GRID = {
    "F": (0.02, 0.03, 0.04),
    "xy": (0.003, 0.005, 0.007, 0.01),
    "th": (0.0002, 0.0003, 0.0005),
    "k": (0.0, 0.03, 0.1),
}


def refloored(C, t, theta, F0, xy0, th0, F, xy, th, k):
    """Covariances (N, 3, 3) with the floors changed (see the module docstring)."""
    C = C.copy()
    C[:, :2, :2] += (F**2 - F0**2) * np.einsum("ni,nj->nij", t, t)
    C[:, 0, 0] += xy**2 - xy0**2
    C[:, 1, 1] += xy**2 - xy0**2
    C[:, 2, 2] += th**2 - th0**2 + (k * theta) ** 2
    return C


def main(argv: list[str]) -> None:
    params = inspect.signature(MonoGroundFrontEnd).parameters
    F0 = params["cov_scale_floor"].default
    xy0, _, th0 = params["cov_floor"].default
    runs = {}
    for d in argv:
        r = edge_errors(Path(d) / "edges.csv")
        c = r["cons"]
        runs[Path(d).name] = (r["e"][c], r["C"][c], r["t"][c], r["theta"][c])
    rows = []
    for F, xy, th, k in itertools.product(*GRID.values()):
        means = [
            nees_of(e, refloored(C, t, theta, F0, xy0, th0, F, xy, th, k)).mean() for e, C, t, theta in runs.values()
        ]
        rows.append((max(means) / min(means), F, xy, th, k, means))
    print(f"defaults: F {F0}, x/y {xy0} m, theta {th0} rad; runs: {' '.join(runs)}")
    for spread, F, xy, th, k, means in sorted(rows)[:20]:
        print(f"F {F} xy {xy} th {th} k {k}: " + " ".join(f"{m:.2f}" for m in means) + f"  (max/min {spread:.2f})")


if __name__ == "__main__":
    main(sys.argv[1:])
