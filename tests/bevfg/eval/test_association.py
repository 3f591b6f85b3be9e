"""Association by index and time, and clear errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.errors import BevfgError
from bevfg.eval import Align, Association, EvalError, associate, ate, evaluate, rte_rre, scale_drift, umeyama
from bevfg.types import Trajectory

from .conftest import curvy_path, straight_line


def test_index_association_requires_equal_lengths(curvy):
    a = associate(curvy, curvy)
    assert a.method is Association.INDEX and a.n_matched == len(curvy) and a.max_dt == 0.0
    with pytest.raises(EvalError, match=r"mismatched lengths: ground truth has 1200 poses, the estimate 1199"):
        associate(curvy, curvy.select(slice(1, None)))
    with pytest.raises(EvalError, match="mismatched lengths"):
        evaluate(curvy, curvy.select(slice(0, 500)))
    with pytest.raises(EvalError, match="mismatched lengths"):
        ate(curvy.poses, curvy.poses[:10])


def test_time_association_nearest_within_tolerance(curvy):
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(curvy), 600, replace=False))
    jitter = rng.uniform(-0.004, 0.004, len(idx))
    jitter[::50] = 0.03  # beyond the 0.01 s tolerance: dropped
    est = Trajectory(curvy.stamps[idx] + jitter, curvy.poses[idx])
    a = associate(curvy, est, by="time", tol=0.01)
    ok = np.abs(jitter) <= 0.01
    assert a.n_matched == ok.sum() and a.n_est == 600
    assert np.array_equal(a.gt_index, idx[ok]) and np.array_equal(a.est_index, np.nonzero(ok)[0])
    assert a.max_dt <= 0.01
    r = evaluate(curvy, est, associate="time")
    assert r.ate_se3.rmse < 1e-9 and r.n_matched == ok.sum()
    assert any("no ground-truth match" in n for n in r.notes)


def test_time_association_is_one_to_one():
    gt = Trajectory(np.array([0.0, 1.0, 2.0]), straight_line(3).poses)
    est = Trajectory(np.array([0.9, 0.995, 1.9]), straight_line(3).poses)
    a = associate(gt, est, by=Association.TIME, tol=0.2)
    assert a.gt_index.tolist() == [1, 2] and a.est_index.tolist() == [1, 2]  # 0.995 beats 0.9 for gt 1.0


def test_time_association_offset(curvy):
    est = Trajectory(curvy.stamps + 1000.0, curvy.poses)
    with pytest.raises(EvalError, match=r"timestamps do not overlap: ground truth spans \[0.000000, 119.900000\] s"):
        associate(curvy, est, by="time")
    assert associate(curvy, est, by="time", offset=-1000.0).n_matched == len(curvy)


def test_non_finite_input_is_named():
    gt = curvy_path(200)
    P = gt.poses.copy()
    P[17, 0, 3] = np.nan
    bad = Trajectory(gt.stamps, P)
    with pytest.raises(EvalError, match="estimate: pose 17 is not finite"):
        evaluate(gt, bad)
    with pytest.raises(EvalError, match="ground truth: pose 17 is not finite"):
        rte_rre(bad, gt, lengths=[50])
    stamps = gt.stamps.copy()
    stamps[3] = np.nan
    with pytest.raises(EvalError, match="timestamp 3 is not finite"):
        associate(gt, Trajectory(stamps, gt.poses), by="time")


def test_errors_are_bevfg_errors_with_clear_messages(curvy):
    with pytest.raises(BevfgError, match="unknown alignment 'sim4'"):
        ate(curvy, curvy, align="sim4")
    with pytest.raises(EvalError, match="unknown association 'frames'"):
        associate(curvy, curvy, by="frames")
    with pytest.raises(EvalError, match="segment lengths must be positive"):
        rte_rre(curvy, curvy, lengths=[100, -5])
    with pytest.raises(EvalError, match="no scale-drift segment fits"):
        scale_drift(curvy, curvy, segment_m=1e5)
    with pytest.raises(EvalError, match=r"poses must be \(N, 3, 3\)"):
        ate(np.zeros((5, 2, 2)), np.zeros((5, 2, 2)))
    with pytest.raises(EvalError, match="umeyama needs"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)))
    still = Trajectory(curvy.stamps, np.repeat(curvy.poses[:1], len(curvy), axis=0))
    with pytest.raises(EvalError, match="does not move"):
        evaluate(still, curvy)


def test_mixed_se2_and_se3_inputs(curvy):
    gt2 = curvy_path(se3=False)
    r = evaluate(curvy, gt2)  # SE(2) estimate against 3-D ground truth with hills
    assert r.planar
    assert r.rte2d.rte_pct < 1e-9  # in the plane the estimate is exact
    assert r.ate_se2.rmse < 1e-9 and r.ate_se3.rmse > 0.5  # the hills are missing in 3-D
    assert ate(curvy, gt2, align=Align.SE2).n == len(curvy)
