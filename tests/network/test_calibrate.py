"""Covariance calibration: NEES of correctly modelled errors is chi^2(3); the fit undoes a known mis-scale."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import se2, se2_exp
from network.calibrate import consistency, fit_scale, nees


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
