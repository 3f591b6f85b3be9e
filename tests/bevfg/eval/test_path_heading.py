"""Path-length ratio and accumulated heading change: hand-computed cases."""

import numpy as np
import pytest

from bevfg.eval import evaluate
from bevfg.eval._checks import EvalError
from bevfg.eval.metrics import path_and_heading


def _circle(radius: float, turn_deg: float, n: int) -> np.ndarray:
    """Body poses (n, 4, 4) driving a left arc of ``turn_deg`` on a circle of ``radius``."""
    a = np.deg2rad(np.linspace(0.0, turn_deg, n))
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 0, 3], P[:, 1, 3] = radius * np.sin(a), radius * (1 - np.cos(a))
    P[:, 0, 0], P[:, 0, 1], P[:, 1, 0], P[:, 1, 1] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return P


def test_a_half_size_arc_turned_less():
    gt, est = _circle(10.0, 90.0, 91), _circle(5.0, 80.0, 91)
    ratio, h_gt, h_est = path_and_heading(gt, est)
    # Chord sums of 90 one-degree steps: 2 r sin(0.5 deg) * 90 and 2 r' sin(80/180 deg) * 90.
    expect = (5.0 * np.sin(np.deg2rad(80 / 180))) / (10.0 * np.sin(np.deg2rad(0.5)))
    assert ratio == pytest.approx(expect, rel=1e-12)
    assert h_gt == pytest.approx(90.0, abs=1e-9) and h_est == pytest.approx(80.0, abs=1e-9)


def test_a_turn_beyond_180_degrees_is_counted_in_full():
    gt = _circle(10.0, -270.0, 271)  # right-hand, three quarters of a circle
    _, h_gt, _ = path_and_heading(gt, gt)
    assert h_gt == pytest.approx(-270.0, abs=1e-9)


def test_evaluate_reports_them_in_its_row():
    gt, est = _circle(20.0, 90.0, 200), _circle(18.0, 85.0, 200)
    row = evaluate(gt, est, lengths=(5.0,)).row()
    chord_ratio = 0.9 * np.sin(np.deg2rad(85 / 398)) / np.sin(np.deg2rad(90 / 398))
    assert row["path_ratio"] == pytest.approx(chord_ratio, rel=1e-9)
    assert row["heading_err_deg"] == pytest.approx(-5.0, abs=1e-9)


def test_shape_mismatch_is_an_error():
    with pytest.raises(EvalError, match="path_and_heading"):
        path_and_heading(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (4, 1, 1)))
