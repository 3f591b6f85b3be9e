"""Numpy weighted 2-D Procrustes, its covariance and RANSAC (bevfg.frontends.procrustes).

Here ``dst ≈ T src`` reads ``p ≈ T_ij q``: the frame-i points ``p`` (dst) come first, as in the
torch solver, whose convention the last test checks against.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from bevfg.frontends.procrustes import procrustes_covariance, ransac_procrustes, weighted_procrustes
from bevfg.geometry import se2, se2_xyt, transform_points


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weighted_procrustes_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-5, 5, (30, 2))
    T_true = se2(*rng.uniform(-1, 1, 3))
    dst = transform_points(T_true, src) + rng.normal(0, 0.3, (30, 2))
    w = rng.uniform(0.1, 3.0, 30)  # non-binary weights: squaring them would change the optimum
    fit = weighted_procrustes(dst, src, w)  # dst ≈ T_ij src: frame-i points first
    assert fit.ok

    def cost(p):
        return np.sum(w * np.sum((dst - transform_points(se2(*p), src)) ** 2, axis=1))

    best = minimize(cost, se2_xyt(T_true), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
    np.testing.assert_allclose(se2_xyt(fit.T_ij), best.x, atol=1e-5, err_msg=f"seed {seed}")
    assert fit.cost == pytest.approx(best.fun, rel=1e-6)


@pytest.mark.parametrize(
    "src,w",
    [
        (np.zeros((5, 2)), np.ones(5)),  # all points identical
        (np.random.default_rng(0).normal(size=(5, 2)), np.zeros(5)),  # zero weights
        (np.ones((1, 2)), np.ones(1)),  # a single point
    ],
    ids=["coincident", "zero-weights", "single"],
)
def test_weighted_procrustes_degenerate_is_flagged_not_nan(src, w):
    fit = weighted_procrustes(src + 1.0, src, w)
    assert not fit.ok
    assert np.all(np.isfinite(fit.T_ij)) and np.all(np.isfinite(fit.T_ji))


def test_ransac_rejects_outliers():
    rng = np.random.default_rng(3)
    src = rng.uniform([3, -6], [20, 6], (200, 2))
    T = se2(1.2, -0.1, 0.05)
    dst = transform_points(T, src) + rng.normal(0, 0.02, (200, 2))
    bad = rng.random(200) < 0.4
    dst[bad] += rng.uniform(-3, 3, (bad.sum(), 2))
    rs = ransac_procrustes(dst, src, np.full(200, 0.02**2), rng=np.random.default_rng(0))
    assert rs.ok
    assert np.mean(rs.inliers[~bad]) > 0.95 and np.mean(rs.inliers[bad]) < 0.05
    np.testing.assert_allclose(se2_xyt(rs.T_ij), se2_xyt(T), atol=0.015)


def test_procrustes_covariance_matches_monte_carlo():
    rng = np.random.default_rng(4)
    src = rng.uniform([3, -6], [20, 6], (40, 2))
    sigma = rng.uniform(0.02, 0.1, 40)
    T = se2(1.0, 0.2, 0.03)
    errs = []
    for _ in range(400):
        dst = transform_points(T, src) + rng.normal(0, 1, (40, 2)) * sigma[:, None]
        fit = weighted_procrustes(dst, src, 1 / sigma**2)
        errs.append(se2_xyt(np.linalg.inv(T) @ fit.T_ij))  # local (right) error
    emp = np.cov(np.array(errs).T)
    cov, s2, _ = procrustes_covariance(transform_points(T, src), src, 1 / sigma**2, T, s2_floor=1.0)
    assert s2 == 1.0  # noise-free residuals: the floor
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), np.sqrt(np.diag(emp)), rtol=0.15)


def test_the_argument_order_and_directions_are_the_torch_solvers():
    """Same (p of frame i, q of frame j, w): torch returns T_ji (q ≈ R p + t), numpy names T_ij and T_ji;
    both covariances are of T_ij with the model p = T_ij q."""
    torch = pytest.importorskip("torch")
    from network.procrustes import procrustes_covariance as torch_cov
    from network.procrustes import weighted_procrustes as torch_procrustes
    from network.se2 import se2_matrix

    rng = np.random.default_rng(5)
    p = rng.uniform([3, -6], [20, 6], (25, 2))
    T_ij = se2(1.3, -0.2, 0.04)
    q = transform_points(np.linalg.inv(T_ij), p) + rng.normal(0, 0.05, (25, 2))
    w = rng.uniform(0.2, 2.0, 25)
    fit = weighted_procrustes(p, q, w)
    res = torch_procrustes(*(torch.from_numpy(a)[None] for a in (p, q, w)))
    T_ji_torch = se2_matrix(res.R, res.t)[0].numpy()
    np.testing.assert_allclose(fit.T_ji, T_ji_torch, atol=1e-9)
    np.testing.assert_allclose(fit.T_ij @ fit.T_ji, np.eye(3), atol=1e-12)
    cov_t = torch_cov(*(torch.from_numpy(a)[None] for a in (p, q, w, fit.T_ij)))[0].numpy()
    cov_n = procrustes_covariance(p, q, w, fit.T_ij, s2_floor=0.0).cov
    np.testing.assert_allclose(cov_n / np.trace(cov_n), cov_t / np.trace(cov_t), rtol=1e-6)  # same Hessian
