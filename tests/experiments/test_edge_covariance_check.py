"""edge_covariance_check: actual against stated edge errors, and the decorrelated copy of a run."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from bevfg.errors import InputFileError, MissingFileError
from experiments.diagnoses import edge_covariance_check as ecc

FIELDS = ["i", "j", "x", "y", "theta", "cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt", "ok"]
FIELDS += ["gt_x", "gt_y", "gt_theta"]


def _write(path, rows):
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)


def _row(k, ex, ey, et, ok=1, gt_x=1.0):
    # stated: sigma_y 0.2 m, sigma_t 0.01 rad, correlation -0.5 -> cov_yt = -0.001, slope -0.025 rad/m
    return dict(
        i=k, j=k + 1, x=gt_x + ex, y=ey, theta=et, cov_xx=0.01, cov_xy=1e-4, cov_xt=2e-5,
        cov_yy=0.04, cov_yt=-0.001, cov_tt=1e-4, ok=ok, gt_x=gt_x, gt_y=0.0, gt_theta=0.0,
    )  # fmt: skip


def test_stats_are_the_hand_computed_ones(tmp_path):
    # errors: lateral +-0.1, yaw = 0.02 * lateral (slope 0.02, correlation +1); forward 0.3, -0.1
    rows = [_row(0, 0.3, 0.1, 0.002), _row(1, -0.1, -0.1, -0.002)]
    rows += [_row(2, 5.0, 1.0, 1.0, ok=0), _row(3, 5.0, 1.0, 1.0, gt_x=float("nan"))]  # both left out
    _write(tmp_path / "edges.csv", rows)
    s = ecc.edge_stats(ecc.read_edges(tmp_path / "edges.csv"))
    assert s["n"] == 2
    assert s["rms_ex"] == pytest.approx(np.sqrt((0.09 + 0.01) / 2))
    assert s["rms_ey"] == pytest.approx(0.1) and s["rms_et"] == pytest.approx(0.002)
    assert s["sig_x"] == pytest.approx(0.1) and s["sig_y"] == pytest.approx(0.2) and s["sig_t"] == pytest.approx(0.01)
    assert s["rho_stated"] == pytest.approx(-0.5) and s["slope_stated"] == pytest.approx(-0.025)
    assert s["rho_actual"] == pytest.approx(1.0) and s["slope_actual"] == pytest.approx(0.02)


def test_decorrelated_copy_zeroes_only_the_cross_terms(tmp_path):
    run = tmp_path / "31"
    run.mkdir()
    _write(run / "edges.csv", [_row(0, 0.3, 0.1, 0.002), _row(1, -0.1, -0.1, -0.002)])
    (run / "config.yaml").write_text("x: 1\n")
    dst = ecc.write_decorrelated(run, tmp_path / "out")
    assert dst == tmp_path / "out" / "31" and (dst / "config.yaml").read_text() == "x: 1\n"
    a, b = ecc.read_edges(run / "edges.csv"), ecc.read_edges(dst / "edges.csv")
    for c in ("x", "y", "theta", "cov_xx", "cov_yy", "cov_tt", "gt_x"):
        np.testing.assert_array_equal(a[c], b[c])
    np.testing.assert_array_equal(b["cov_yt"], 0.0)
    with (dst / "edges.csv").open() as f:
        assert all(float(r["cov_xy"]) == 0.0 and float(r["cov_xt"]) == 0.0 for r in csv.DictReader(f))
    with pytest.raises(FileExistsError, match="exists"):
        ecc.write_decorrelated(run, tmp_path / "out")


def test_bad_edges_files_name_the_file(tmp_path):
    with pytest.raises(MissingFileError, match=r"edges\.csv of a bevfg run not found"):
        ecc.read_edges(tmp_path / "edges.csv")
    (tmp_path / "edges.csv").write_text("i,j,x\n0,1,0.5\n")
    with pytest.raises(InputFileError, match="missing columns"):
        ecc.read_edges(tmp_path / "edges.csv")
    _write(tmp_path / "edges.csv", [_row(0, 0.3, 0.1, 0.002) | {"y": "abc"}])
    with pytest.raises(InputFileError, match=r"edges\.csv:2: could not convert"):
        ecc.read_edges(tmp_path / "edges.csv")


def test_nees_by_gap_by_hand(tmp_path):
    # diagonal covariances, errors along x only from T_gt = (1, 0, 0): NEES = ex^2 / cov_xx exactly
    rows = [
        dict(_row(0, 0.1, 0.0, 0.0), cov_xy=0, cov_xt=0, cov_yt=0),
        dict(_row(1, -0.1, 0.0, 0.0), cov_xy=0, cov_xt=0, cov_yt=0),
    ]
    far = dict(_row(2, 0.3, 0.0, 0.0), cov_xy=0, cov_xt=0, cov_yt=0, j=4)  # gap 2: NEES 9, beyond the 95 % bound
    _write(tmp_path / "edges.csv", [*rows, far])
    by = ecc.nees_by_gap(ecc.read_edges(tmp_path / "edges.csv"))
    assert sorted(by) == [1, 2] and by[1].n == 2 and by[2].n == 1
    assert by[1].nees_median == pytest.approx(1.0) and by[1].coverage95 == 1.0
    assert by[2].nees_mean == pytest.approx(9.0) and by[2].coverage95 == 0.0
