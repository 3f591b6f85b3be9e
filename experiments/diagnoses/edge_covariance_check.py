"""How the front end's stated edge covariances compare with its edges' actual errors.

For each run directory of ``bevfg run`` whose ``edges.csv`` carries the ground truth
(``gt_x, gt_y, gt_theta``: a simulator world), over the edges the graph uses (``ok``): the
RMS of the forward, lateral and yaw errors against the RMS of the stated sigmas, the stated
lateral-yaw correlation (median of ``cov_yt / sqrt(cov_yy cov_tt)``) against the errors'
correlation, and the yaw shift per metre of lateral correction that the stated covariance
implies (median ``cov_yt / cov_yy``) against the errors' regression slope of yaw on
lateral. Where a tighter lateral source (a wheel log) corrects an edge's lateral, the graph
moves its yaw by the stated slope times that correction::

    .venv/bin/python -m experiments.diagnoses.edge_covariance_check runs/30 runs/31 runs/32 runs/33

A second table gives, per run and frame gap, the edges' NEES (``network.calibrate.nees``,
errors ``T_est = T_gt exp(xi)`` against the stated covariances: chi^2(3) where they are right,
median 2.37, 95 % below 7.81).

``--decorrelate OUT`` also copies each run to ``OUT/<run name>`` with the off-diagonal terms
of its edges' covariances (``cov_xy, cov_xt, cov_yt``) set to 0, to re-fuse with
``experiments.fusion_table``.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, MissingFileError
from bevfg.geometry import se2
from network.calibrate import Consistency, consistency, nees

_COV = ("cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt")
_COLUMNS = ("i", "j", "x", "y", "theta", "gt_x", "gt_y", "gt_theta", *_COV, "ok")


def read_edges(path: Path) -> dict[str, np.ndarray]:
    """The columns ``_COLUMNS`` of an ``edges.csv`` as float arrays (N,), rows with a ground truth only."""
    if not path.is_file():
        raise MissingFileError(path, "edges.csv of a bevfg run")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in _COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputFileError(path, f"missing columns {missing}")
        try:
            rows = [[float(r[c]) for c in _COLUMNS] for r in reader]
        except ValueError as exc:
            raise InputFileError(path, str(exc), line=reader.line_num) from exc
    a = np.asarray(rows, dtype=np.float64).reshape(-1, len(_COLUMNS))
    a = a[(a[:, _COLUMNS.index("ok")] > 0) & np.isfinite(a[:, _COLUMNS.index("gt_x")])]
    return {c: a[:, k] for k, c in enumerate(_COLUMNS)}


def edge_stats(e: dict[str, np.ndarray]) -> dict[str, float]:
    """Actual against stated error figures of the edges ``e`` (see the module docstring)."""
    ex, ey = e["x"] - e["gt_x"], e["y"] - e["gt_y"]
    et = np.angle(np.exp(1j * (e["theta"] - e["gt_theta"])))
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    return {
        "n": float(len(ex)),
        "rms_ex": rms(ex),
        "sig_x": float(np.sqrt(np.mean(e["cov_xx"]))),
        "rms_ey": rms(ey),
        "sig_y": float(np.sqrt(np.mean(e["cov_yy"]))),
        "rms_et": rms(et),
        "sig_t": float(np.sqrt(np.mean(e["cov_tt"]))),
        "rho_stated": float(np.median(e["cov_yt"] / np.sqrt(e["cov_yy"] * e["cov_tt"]))),
        "rho_actual": float(np.corrcoef(ey, et)[0, 1]),
        "slope_stated": float(np.median(e["cov_yt"] / e["cov_yy"])),
        "slope_actual": float(np.polyfit(ey, et, 1)[0]),
    }


def nees_by_gap(e: dict[str, np.ndarray]) -> dict[int, Consistency]:
    """NEES consistency of the edges ``e`` per frame gap ``j - i``."""
    xx, xy, xt, yy, yt, tt = (e[c] for c in _COV)
    cov = np.stack([np.stack([xx, xy, xt], -1), np.stack([xy, yy, yt], -1), np.stack([xt, yt, tt], -1)], -2)
    v = nees(se2(e["gt_x"], e["gt_y"], e["gt_theta"]), se2(e["x"], e["y"], e["theta"]), cov)
    gap = (e["j"] - e["i"]).astype(int)
    return {int(g): consistency(v[gap == g]) for g in np.unique(gap)}


def write_decorrelated(run: Path, out: Path) -> Path:
    """Copy of the run directory ``run`` under ``out`` whose edges have diagonal covariances."""
    dst = out / run.name
    if dst.exists():
        raise FileExistsError(f"{dst}: exists; pick an empty --decorrelate directory")
    shutil.copytree(run, dst)
    with (run / "edges.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = list(reader.fieldnames or []), list(reader)
    for r in rows:
        r.update(cov_xy="0", cov_xt="0", cov_yt="0")
    with (dst / "edges.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return dst


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run directories of bevfg run (edges.csv with gt_*)")
    ap.add_argument("--decorrelate", metavar="OUT", help="also write each run with diagonal edge covariances here")
    args = ap.parse_args(argv)
    print(
        "| run | edges | forward err RMS / stated m | lateral err RMS / stated m | yaw err RMS / stated rad "
        "| rho(lat, yaw) stated / actual | yaw per lateral stated / actual rad/m |"
    )
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        s = edge_stats(read_edges(Path(run) / "edges.csv"))
        print(
            f"| {run} | {s['n']:.0f} | {s['rms_ex']:.3f} / {s['sig_x']:.3f} | {s['rms_ey']:.3f} / {s['sig_y']:.3f} "
            f"| {s['rms_et']:.4f} / {s['sig_t']:.4f} | {s['rho_stated']:+.2f} / {s['rho_actual']:+.2f} "
            f"| {s['slope_stated']:+.3f} / {s['slope_actual']:+.3f} |"
        )
        if args.decorrelate:
            print(f"  decorrelated copy: {write_decorrelated(Path(run), Path(args.decorrelate))}")
    print("\n| run | gap | edges | NEES median | NEES mean | within the 95 % bound |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        for g, c in nees_by_gap(read_edges(Path(run) / "edges.csv")).items():
            print(f"| {run} | {g} | {c.n} | {c.nees_median:.2f} | {c.nees_mean:.1f} | {100 * c.coverage95:.0f} % |")


if __name__ == "__main__":
    main()
