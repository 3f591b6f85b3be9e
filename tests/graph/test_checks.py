"""Measurement checks and screening: each bad case gives its counter and reason; the ledger counts them."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import se2
from bevfg.types import RelativePose
from graph import checks
from graph.config import GraphConfig, SensorsConfig
from graph.measurements import GyroIncrement, WheelIncrement
from graph.records import Ledger, Rejection

COV = np.diag([0.05, 0.05, 0.01]) ** 2
T = se2(1.0, 0.1, 0.05)
NAN = np.full((3, 3), np.nan)


@pytest.mark.parametrize(
    "edge, counter",
    [
        (RelativePose(4, 5, T, COV), None),
        (RelativePose(4, 5, T, None), None),
        (RelativePose(4, 5, NAN, COV), "rejected_nonfinite"),
        (RelativePose(4, 5, np.eye(2), COV), "rejected_nonfinite"),
        (RelativePose(4, 5, T, COV, ok=False), "rejected_not_ok"),
        (RelativePose(4, 5, np.diag([2.0, 1.0, 1.0]), COV), "rejected_bad_pose"),
        (RelativePose(4, 5, T, np.eye(2)), "rejected_bad_cov"),
        (RelativePose(4, 5, T, NAN), "rejected_nonfinite"),
        (RelativePose(4, 5, T, -np.eye(3)), "rejected_bad_cov"),
    ],
)
def test_visual_checks_name_the_counter(edge, counter):
    vc = GraphConfig().visual
    got = checks.visual_pose_rejection(4, 5, np.asarray(edge.T_ij), edge.ok) or checks.visual_cov_rejection(
        4, 5, edge, vc
    )
    assert (got.counter if got else None) == counter, got
    if got:
        assert got.reason.startswith("edge (4, 5)")


@pytest.mark.parametrize(
    "wheel, stamp_ok, counter",
    [
        (WheelIncrement(T, COV), True, None),
        (WheelIncrement(T, NAN), True, "rejected_nonfinite"),
        (WheelIncrement(T, COV), False, "rejected_index"),
        (WheelIncrement(np.diag([1.5, 1.0, 1.0]), COV), True, "rejected_bad_pose"),
        (WheelIncrement(T, -10 * np.eye(3)), True, "rejected_bad_cov"),
    ],
)
def test_wheel_checks_name_the_counter(wheel, stamp_ok, counter):
    got = checks.wheel_rejection(wheel, GraphConfig().wheel, stamp_ok)
    assert (got.counter if got else None) == counter, got


@pytest.mark.parametrize(
    "gyro, stamp_ok, counter",
    [
        (GyroIncrement(0.1, 1e-6), True, None),
        (GyroIncrement(np.nan, 1e-6), True, "rejected_nonfinite"),
        (GyroIncrement(0.1, -1.0), True, "rejected_bad_cov"),
        (GyroIncrement(0.1, 1e-6), False, "rejected_index"),
    ],
)
def test_gyro_checks_name_the_counter(gyro, stamp_ok, counter):
    got = checks.gyro_rejection(gyro, stamp_ok)
    assert (got.counter if got else None) == counter, got


def test_screen_visual_keeps_the_k_most_recent_and_records_the_rest():
    cfg = GraphConfig(max_visual_edges=2)
    ledger = Ledger()
    edges = [RelativePose(i, 9, T, COV) for i in (8, 5, 7, 6)] + [RelativePose(8, 9, T, COV)]
    outside = Rejection("rejected_outside_window", "edge outside")
    kept = checks.screen_visual(9, edges, lambda i, j: outside if i == 5 else None, cfg, ledger)
    assert [e.i for e in kept] == [8, 7]
    st = ledger.stats
    assert (st.rejected_outside_window, st.rejected_index, st.dropped_over_k) == (1, 1, 1)
    assert [r.reason for r in ledger.edges if r.i == 6] == ["beyond the K=2 most recent edges"]
    assert len(ledger.events) == 2  # rejections warn, the K cap does not
    assert any("given twice" in m for m in ledger.events)


def test_screening_ignores_switched_off_sensors():
    cfg = GraphConfig(sensors=SensorsConfig(visual=False, gyro=False))
    ledger = Ledger()
    assert checks.screen_visual(9, [RelativePose(8, 9, T, COV)], lambda i, j: None, cfg, ledger) == []
    assert checks.screen_gyro(9, 8, GyroIncrement(0.1, 1e-6), cfg, True, ledger) is None
    assert ledger.stats.ignored_by_config == 2 and ledger.events == []
    assert checks.screen_wheel(9, 8, None, cfg.wheel, True, ledger) is None
