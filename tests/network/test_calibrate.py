"""Covariance calibration: NEES of correctly modelled errors is chi^2(3); the fit undoes a known mis-scale."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import se2, se2_exp
from network.calibrate import (
    MIN_EDGES_PER_GAP,
    _mad,
    consistency,
    edge_shape_covariance,
    fit_edge_shape,
    fit_scale,
    nearest_correlation,
    nees,
    robust_correlation,
    robust_std,
)


@pytest.mark.parametrize("true_scale", [1.0, 4.0, 0.25])
def test_nees_and_scale_fit(true_scale):
    rng = np.random.default_rng(0)
    n = 4000
    A = rng.normal(size=(n, 3, 3)) * np.array([0.1, 0.05, 0.01])[:, None]
    cov = A @ A.transpose(0, 2, 1) + np.diag([1e-3, 1e-3, 1e-5])
    xi = np.stack([rng.multivariate_normal(np.zeros(3), c * true_scale) for c in cov])
    T_gt = se2(rng.normal(size=n), rng.normal(size=n), rng.uniform(-3, 3, n))
    T_est = T_gt @ se2_exp(xi)
    v = nees(T_gt, T_est, cov)
    s = fit_scale(v)
    assert s == pytest.approx(true_scale, rel=0.08)
    c = consistency(v / s)
    assert 2.8 < c.nees_mean < 3.2 and 0.93 < c.coverage95 < 0.97
    if true_scale == 1.0:
        assert consistency(v).coverage95 == pytest.approx(0.95, abs=0.015)


# ---------------------------------------------------------------- edge shape


def test_robust_std_of_a_hand_made_sample():
    # median of z^2 is 1, so the std is 1 / sqrt(0.45494) = 1.4826 (the MAD's Gaussian constant)
    assert robust_std(np.array([1.0, -1.0, 1.0, -1.0, 0.5, -3.0, 1.0])) == pytest.approx(1.4826, abs=1e-4)


def test_robust_correlation_known_answers():
    u = np.array([0.3, -1.2, 2.0, 0.7, -0.4, 1.1, -2.2])
    assert robust_correlation(u, u) == pytest.approx(1.0)
    assert robust_correlation(u, -3.0 * u) == pytest.approx(-1.0)
    # u = (2, -2, 1, -1), v = (1, -1, 2, -2): equal MADs (1.5), so the ratios keep them; u + v = 1.5 (2, -2, 2, -2)
    # has MAD 3 / 1.5 = 2 and u - v = (1, -1, -1, 1) MAD 1 / 1.5: rho = (4 - 4/9) / (4 + 4/9) = 0.8
    u, v = np.array([2.0, -2.0, 1.0, -1.0]), np.array([1.0, -1.0, 2.0, -2.0])
    assert _mad(u) == _mad(v) == 1.5
    assert robust_correlation(u, v) == pytest.approx(0.8)
    rng = np.random.default_rng(3)
    x = rng.multivariate_normal([0, 0], [[4.0, 0.6 * 2 * 0.1], [0.6 * 2 * 0.1, 0.01]], size=20000)
    assert robust_correlation(x[:, 0], x[:, 1]) == pytest.approx(0.6, abs=0.03)


def test_nearest_correlation_keeps_a_valid_matrix_and_repairs_an_invalid_one():
    r = np.array([0.2, -0.3, 0.5])
    np.testing.assert_allclose(nearest_correlation(r), r, atol=1e-12)
    bad = nearest_correlation(np.array([0.9, 0.9, -0.9]))  # eigenvalues of the input: one is negative
    C = np.array([[1, bad[0], bad[1]], [bad[0], 1, bad[2]], [bad[1], bad[2], 1]])
    assert np.linalg.eigvalsh(C).min() > 0.03


def test_edge_shape_covariance_by_hand():
    cov = np.array([[4.0, -1.0, 0.1], [-1.0, 1.0, -0.09], [0.1, -0.09, 0.01]])
    one = {"gaps": [3], "scale": [[0.5, 2.0, 1.0]], "corr": [[0.0, 0.0, 0.5]]}
    # D = diag(0.5 * 2, 2 * 1, 1 * 0.1): variances 1, 4, 0.01; cov_yt = 0.5 * 2 * 0.1
    want = np.array([[1.0, 0.0, 0.0], [0.0, 4.0, 0.1], [0.0, 0.1, 0.01]])
    for gap in (1, 3, 12):  # held beyond the only gap
        np.testing.assert_allclose(edge_shape_covariance(cov, gap, one), want, atol=1e-12)
    two = {"gaps": [3, 9], "scale": [[1, 1, 1], [3, 3, 3]], "corr": [[0, 0, 0], [0, 0, 0.6]]}
    mid = edge_shape_covariance(np.diag([1.0, 1.0, 1.0]), 6, two)  # half way: scale 2, r_yt 0.3
    np.testing.assert_allclose(mid, [[4, 0, 0], [0, 4, 1.2], [0, 1.2, 4]], atol=1e-12)


def _shaped_edges(rng, n, scale, corr):
    """Edges with Procrustes-like covariances and errors drawn from the shape (scale, corr) of them."""
    A = rng.normal(size=(n, 3, 3)) * np.array([0.1, 0.05, 0.01])[:, None]
    cov = A @ A.transpose(0, 2, 1) + np.diag([1e-3, 1e-3, 1e-5])
    shape = {"gaps": [0], "scale": [scale], "corr": [corr]}
    xi = np.stack([rng.multivariate_normal(np.zeros(3), edge_shape_covariance(c, 0, shape)) for c in cov])
    return xi, cov


def test_fit_edge_shape_recovers_a_known_shape_per_gap():
    rng = np.random.default_rng(5)
    truth = {3: ([2.0, 0.1, 0.3], [0.1, -0.2, 0.5]), 6: ([1.0, 0.2, 0.5], [0.0, 0.3, 0.6])}
    parts = [(*_shaped_edges(rng, 3000, *truth[g]), np.full(3000, g)) for g in (3, 6)]
    xi, cov, gap = (np.concatenate(p) for p in zip(*parts, strict=True))
    few = _shaped_edges(rng, MIN_EDGES_PER_GAP - 1, [1, 1, 1], [0, 0, 0])
    xi, cov, gap = np.concatenate([xi, few[0]]), np.concatenate([cov, few[1]]), np.r_[gap, np.full(len(few[0]), 9)]
    fit = fit_edge_shape(xi, cov, gap)
    assert fit["gaps"] == [3, 6] and fit["n"] == [3000, 3000]  # gap 9 has too few edges
    for k, g in enumerate((3, 6)):
        np.testing.assert_allclose(fit["scale"][k], truth[g][0], rtol=0.06)
        # the MAD-based correlation's sampling std is about (1 - rho^2) / sqrt(0.37 n) = 0.03 here
        np.testing.assert_allclose(fit["corr"][k], truth[g][1], atol=0.09)
    T_gt = se2(rng.normal(size=len(gap)), rng.normal(size=len(gap)), rng.uniform(-3, 3, len(gap)))
    T_est = T_gt @ se2_exp(xi)
    shaped = np.stack([edge_shape_covariance(c, g, fit) for c, g in zip(cov, gap, strict=True)])
    c = consistency(nees(T_gt, T_est, shaped)[gap < 9])
    assert 2.2 < c.nees_median < 2.55 and 0.93 < c.coverage95 < 0.97
    diag = fit_edge_shape(xi, cov, gap, correlations=False)
    assert diag["corr"] == [[0.0, 0.0, 0.0]] * 2 and diag["corr_measured"] == fit["corr"]
    for k in range(2):  # the same axis factors up to the joint one, refit for the diagonal
        ratio = np.asarray(diag["scale"][k]) / np.asarray(fit["scale"][k])
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    shaped = np.stack([edge_shape_covariance(c, g, diag) for c, g in zip(cov, gap, strict=True)])
    assert consistency(nees(T_gt, T_est, shaped)[gap < 9]).nees_median == pytest.approx(2.366, abs=0.01)
    with pytest.raises(ValueError, match="no frame gap"):
        fit_edge_shape(few[0], few[1], np.full(len(few[0]), 3))
