"""Weighted 2-D Procrustes: known answers, brute force, reflection, degenerate input, gradients, NEES."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from bevfg.geometry import se2, se2_inverse, se2_log, se2_xyt
from network.procrustes import (
    DEGENERATE_STD,
    inverse_3x3,
    pitch_aware_translation,
    procrustes_covariance,
    weighted_procrustes,
)
from network.se2 import se2_inverse as se2_inverse_t
from network.se2 import se2_matrix

RNG_SEED = 7


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:2, :2].T + T[:2, 2]


def _solve(p, q, w, **kw):
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
    return weighted_procrustes(t(p), t(q), t(w), **kw)


def _T(res) -> np.ndarray:
    return se2_matrix(res.R, res.t).numpy()


@pytest.mark.parametrize("xyt", [(1.5, -0.3, 0.2), (-4.0, 2.0, -2.9), (0.0, 0.0, 0.0), (0.7, 0.1, np.pi - 1e-3)])
@pytest.mark.parametrize("batch", [1, 3])
def test_exact_recovery_with_non_binary_weights(xyt, batch):
    rng = np.random.default_rng(RNG_SEED)
    p = rng.uniform(-20, 20, size=(batch, 50, 2))
    w = rng.uniform(0.05, 3.0, size=(batch, 50))
    T_ji = se2(*xyt)
    q = _apply(T_ji, p)
    res = _solve(p, q, w)
    np.testing.assert_allclose(_T(res), np.broadcast_to(T_ji, (batch, 3, 3)), atol=1e-9, err_msg=f"case {xyt}")
    assert res.ok.all()
    np.testing.assert_allclose(torch.linalg.det(res.R).numpy(), 1.0, atol=1e-12)


def _brute_force(p, q, w, proper=True):
    """Minimise sum w |q - (R p + t)|^2 numerically over (theta, tx, ty) from many starts."""

    def cost(x):
        c, s = np.cos(x[0]), np.sin(x[0])
        R = np.array([[c, -s], [s, c]])
        if not proper:
            R = R @ np.diag([1.0, -1.0])
        r = q - (p @ R.T + x[1:])
        return float((w * (r**2).sum(-1)).sum())

    best = min(
        (minimize(cost, [th, 0.0, 0.0], method="BFGS", options={"gtol": 1e-12}) for th in np.linspace(-3, 3, 7)),
        key=lambda r: r.fun,
    )
    return best.x, best.fun, cost


def test_matches_brute_force_minimiser_with_noise():
    rng = np.random.default_rng(1)
    p = rng.uniform(-10, 10, size=(40, 2))
    q = _apply(se2(0.8, -1.2, 0.6), p) + rng.normal(0, 0.5, size=p.shape)
    w = rng.uniform(0.0, 1.0, size=40) ** 2  # very non-binary
    res = _solve(p[None], q[None], w[None])
    x, fun, cost = _brute_force(p, q, w)
    xyt = se2_xyt(_T(res)[0])
    own = cost(np.array([xyt[2], xyt[0], xyt[1]]))
    assert own <= fun + 1e-9, f"closed form cost {own} above brute force {fun}"
    np.testing.assert_allclose(xyt, [x[1], x[2], x[0]], atol=1e-5)


def test_weights_are_applied_once_not_squared():
    # Two clusters pull the translation; with w applied once the optimum is the w-weighted mean.
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0], [6.0, 5.0], [5.0, 6.0]])
    shift = np.array([[1.0, 0.0]] * 3 + [[3.0, 0.0]] * 3)
    w = np.array([1.0, 1.0, 1.0, 3.0, 3.0, 3.0])
    res = _solve(p[None], (p + shift)[None], w[None], R_fixed=torch.eye(2, dtype=torch.float64)[None])
    np.testing.assert_allclose(res.t.numpy()[0], [(1 * 1 + 3 * 3) / 4, 0.0], atol=1e-12)


def test_reflection_gives_best_proper_rotation():
    rng = np.random.default_rng(3)
    p = rng.uniform(-5, 5, size=(30, 2))
    q = p * np.array([1.0, -1.0]) + np.array([2.0, 1.0])  # a mirror image: no rotation fits exactly
    w = rng.uniform(0.2, 1.0, size=30)
    res = _solve(p[None], q[None], w[None])
    R = res.R.numpy()[0]
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(2), atol=1e-12)
    _x, fun, cost = _brute_force(p, q, w, proper=True)
    xyt = se2_xyt(_T(res)[0])
    assert cost(np.array([xyt[2], xyt[0], xyt[1]])) <= fun + 1e-8
    # the best *improper* fit is exact, the proper one is not: the solver did not return a reflection
    assert _brute_force(p, q, w, proper=False)[1] < 1e-10 < fun


@pytest.mark.parametrize(
    "case",
    ["all_zero", "collinear", "single_point", "coincident"],
)
def test_degenerate_input_is_finite_and_flagged(case):
    rng = np.random.default_rng(5)
    p = rng.uniform(-5, 5, size=(20, 2))
    w = rng.uniform(0.1, 1.0, size=20)
    if case == "all_zero":
        w = np.zeros(20)
    elif case == "collinear":
        p = np.stack([np.linspace(-5, 5, 20), 0.5 * np.linspace(-5, 5, 20) + 1.0], axis=-1)
    elif case == "single_point":
        w = np.zeros(20)
        w[4] = 1.0
    else:
        p = np.ones((20, 2))
    q = _apply(se2(1.0, 2.0, 0.3), p)
    pt = torch.tensor(p[None], requires_grad=True)
    qt = torch.tensor(q[None], requires_grad=True)
    wt = torch.tensor(w[None], requires_grad=True)
    res = weighted_procrustes(pt, qt, wt)
    assert not res.ok.item(), f"{case} not flagged"
    assert torch.isfinite(res.R).all() and torch.isfinite(res.t).all(), case
    T_ij = se2_inverse_t(se2_matrix(res.R, res.t))
    cov = procrustes_covariance(pt, qt, wt, T_ij, res.ok)
    assert torch.isfinite(cov).all(), case
    np.testing.assert_allclose(cov.detach().numpy()[0], np.diag(np.square(DEGENERATE_STD)), err_msg=case)
    (res.R.sum() + res.t.sum() + T_ij.sum()).backward()
    for g in (pt.grad, qt.grad, wt.grad):
        assert g is None or torch.isfinite(g).all(), f"{case}: non-finite gradient"


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="expected p, q"):
        weighted_procrustes(torch.zeros(1, 5, 2), torch.zeros(1, 4, 2), torch.ones(1, 5))


def test_gradcheck_float64():
    rng = np.random.default_rng(11)
    p = torch.tensor(rng.uniform(-5, 5, size=(2, 8, 2)), requires_grad=True)
    q = torch.tensor(rng.uniform(-5, 5, size=(2, 8, 2)), requires_grad=True)
    w = torch.tensor(rng.uniform(0.1, 1.0, size=(2, 8)), requires_grad=True)

    def f(p, q, w):
        r = weighted_procrustes(p, q, w)
        T_ij = se2_inverse_t(se2_matrix(r.R, r.t))
        return r.R, r.t, procrustes_covariance(p, q, w, T_ij, None, 0.01, 0.001)

    assert torch.autograd.gradcheck(f, (p, q, w), eps=1e-6, atol=1e-5)


def test_inverse_3x3():
    M = torch.tensor(np.random.default_rng(0).normal(size=(5, 3, 3)))
    np.testing.assert_allclose((inverse_3x3(M) @ M).numpy(), np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-9)


def test_covariance_is_invariant_to_weight_scale():
    rng = np.random.default_rng(2)
    p = torch.tensor(rng.uniform(-10, 10, size=(1, 30, 2)))
    q = p + torch.tensor(rng.normal(0, 0.1, size=(1, 30, 2)))
    w = torch.tensor(rng.uniform(0.2, 1.0, size=(1, 30)))
    r = weighted_procrustes(p, q, w)
    T = se2_inverse_t(se2_matrix(r.R, r.t))
    c1 = procrustes_covariance(p, q, w, T)
    c2 = procrustes_covariance(p, q, 37.0 * w, T)
    np.testing.assert_allclose(c1.numpy(), c2.numpy(), rtol=1e-10)


def _nees_trials(n_trials: int, n_pts: int, sigma: float, w_low: float, seed: int):
    """NEES of T_ij with its Procrustes covariance; noise std sigma / sqrt(w) per point and axis."""
    rng = np.random.default_rng(seed)
    xyt = np.stack([rng.uniform(-3, 3, n_trials), rng.uniform(-1, 1, n_trials), rng.uniform(-0.3, 0.3, n_trials)], -1)
    T_ij = se2(xyt[:, 0], xyt[:, 1], xyt[:, 2])  # (T, 3, 3)
    p = np.stack([rng.uniform(0, 25.6, (n_trials, n_pts)), rng.uniform(-12.8, 12.8, (n_trials, n_pts))], -1)
    w = rng.uniform(w_low, 1.0, size=(n_trials, n_pts))
    T_ji = se2_inverse(T_ij)
    q = np.einsum("tij,tnj->tni", T_ji[:, :2, :2], p) + T_ji[:, None, :2, 2]
    q = q + rng.normal(size=q.shape) * sigma / np.sqrt(w)[..., None]
    pt, qt, wt = (torch.tensor(a) for a in (p, q, w))
    r = weighted_procrustes(pt, qt, wt)
    T_hat = se2_inverse_t(se2_matrix(r.R, r.t))
    cov = procrustes_covariance(pt, qt, wt, T_hat, r.ok).numpy()
    xi = se2_log(se2_inverse(T_hat.numpy()) @ T_ij)  # T_true = T_hat exp(xi): local error
    nees = np.einsum("ti,tij,tj->t", xi, np.linalg.inv(cov), xi)
    return nees


@pytest.mark.parametrize(("w_low", "sigma"), [(1.0, 0.15), (0.5, 0.5)])
def test_covariance_nees_is_consistent(w_low, sigma):
    # 4000 trials of 40 points, no floor. Tolerance: mean NEES in [2.75, 3.25] (the sampling
    # std of the mean of chi2(3) over 4000 trials is 0.04; the rest allows the small bias of the
    # effective-sample-size dof with unequal weights), 95 % ellipse coverage in [0.93, 0.97].
    nees = _nees_trials(4000, 40, sigma=sigma, w_low=w_low, seed=int(10 * w_low))
    assert 2.75 < nees.mean() < 3.25, f"mean NEES {nees.mean():.3f} (w in [{w_low}, 1], sigma {sigma})"
    coverage = (nees < 7.815).mean()  # chi2(3) 95 % quantile
    assert 0.93 < coverage < 0.97, f"95 % ellipse coverage {coverage:.3f}"


def _pitched_pair(rng, n=40, xyt=(1.4, 0.1, 0.03), delta=0.006, h=1.65):
    """Ground keypoints q of frame j 5-25 m ahead, and p in frame i such that q = R p + t + δ [g(q_x), 0]."""
    q = np.c_[rng.uniform(5, 25, n), rng.uniform(-8, 8, n)]
    T = se2(*xyt)
    g = (q[:, 0] ** 2 + h**2) / h
    p = (q - T[:2, 2] - np.c_[delta * g, np.zeros(n)]) @ T[:2, :2]  # R^T (q - t - shift)
    return p, q, rng.uniform(0.2, 1.0, n), T


def test_pitch_aware_translation_recovers_a_known_pitch_change():
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)[None]  # noqa: E731
    p, q, w, T = _pitched_pair(np.random.default_rng(3))
    R = t(T[:2, :2])
    tt, delta = pitch_aware_translation(t(p), t(q), t(w), R, 1.65, 1e-12)
    np.testing.assert_allclose(tt[0].numpy(), T[:2, 2], atol=1e-7)
    assert delta.item() == pytest.approx(0.006, abs=1e-9)
    # plain Procrustes, blind to the pitch, is off by a tenth of the step forward
    plain = weighted_procrustes(t(p), t(q), t(w), R_fixed=R)
    assert abs(plain.t[0, 0].item() - T[0, 2]) > 0.1
    # the ridge shrinks the pitch toward zero and, at its limit, gives Procrustes' translation back
    _, d_mid = pitch_aware_translation(t(p), t(q), t(w), R, 1.65, 1e3)
    assert 0 < d_mid.item() < 0.006
    t_inf, d_inf = pitch_aware_translation(t(p), t(q), t(w), R, 1.65, 1e12)
    assert abs(d_inf.item()) < 1e-9
    np.testing.assert_allclose(t_inf.numpy(), plain.t.numpy(), atol=1e-6)


def test_pitch_aware_translation_degenerate_and_bad_input():
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)[None]  # noqa: E731
    p, q, w, T = _pitched_pair(np.random.default_rng(4))
    R = t(T[:2, :2])
    q_same = np.c_[np.full(len(q), 10.0), q[:, 1]]  # every keypoint at one distance: pitch = translation
    for qq, ww in ((q, np.zeros_like(w)), (q_same, w)):
        tt, d = pitch_aware_translation(t(p), t(qq), t(ww), R, 1.65, 1e3)
        assert torch.isfinite(tt).all() and torch.isfinite(d).all()
    with pytest.raises(ValueError, match="ridge"):
        pitch_aware_translation(t(p), t(q), t(w), R, 1.65, 0.0)


def test_pitch_aware_translation_gradcheck():
    rng = np.random.default_rng(5)
    p, q, w, T = _pitched_pair(rng, n=8)
    args = [torch.tensor(a[None], requires_grad=True) for a in (p, q, w)]
    R = torch.tensor(T[:2, :2][None], requires_grad=True)

    def f(p, q, w, R):
        return pitch_aware_translation(p, q, w, R, 1.65, 10.0)

    assert torch.autograd.gradcheck(f, (*args, R), eps=1e-6, atol=1e-5)
