"""Initial values: the consensus ignores an outlier prediction; the constant-velocity step repeats the last one."""

from __future__ import annotations

import numpy as np

from bevfg.geometry import se2
from graph.initial import consensus, velocity_step


def test_consensus_picks_the_prediction_the_voters_agree_with():
    info = np.diag([1.0 / 0.1**2, 1.0 / 0.1**2, 1.0 / 0.01**2])
    good, close, outlier = se2(1.0, 0.0, 0.0), se2(1.05, 0.02, 0.001), se2(4.0, -2.0, 0.4)
    preds = [outlier, good, close]  # the outlier first: order must not decide
    voters = [(p, info) for p in preds] + [(se2(1.02, 0.0, 0.0), info)]
    assert consensus(preds, voters) is good
    assert consensus([outlier], [(outlier, info), (good, info), (close, info)]) is outlier  # the only one
    # A tie on inliers goes to the smaller capped cost.
    best = consensus([good, close], [(good, info), (close, info), (se2(1.0, 0.0, 0.0), info)])
    assert best is good


def test_velocity_step_repeats_the_last_step_scaled():
    T_wa, T_wb = se2(0.0, 0.0, 0.0), se2(1.0, 0.0, 0.0)
    np.testing.assert_allclose(velocity_step(T_wa, T_wb, 2.0), se2(2.0, 0.0, 0.0), atol=1e-12)
    arc = velocity_step(se2(0.0, 0.0, 0.0), se2(np.sin(0.2), 1 - np.cos(0.2), 0.2), 1.0)  # unit-radius arc
    np.testing.assert_allclose(arc, se2(np.sin(0.2), 1 - np.cos(0.2), 0.2), atol=1e-12)
    np.testing.assert_allclose(velocity_step(T_wa, T_wb, 0.0), np.eye(3), atol=1e-12)
