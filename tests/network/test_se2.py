"""Torch SE(2): agreement with bevfg.geometry, pose properties, shapes over batch sizes, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevfg import geometry as g
from network.se2 import se2_from_xyt, se2_inverse, se2_matrix, se2_theta, se2_xyt, wrap_angle


def _xyt(batch: int, seed: int = 3) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    xi = rng.uniform([-5.0, -5.0, -np.pi + 1e-3], [5.0, 5.0, np.pi - 1e-3], size=(batch, 3))
    return torch.as_tensor(xi, dtype=torch.float64)


@pytest.mark.parametrize("batch", [1, 4, 9])
def test_shapes_and_agreement_with_the_numpy_module(batch):
    xi = _xyt(batch)
    T = se2_from_xyt(xi)
    assert T.shape == (batch, 3, 3) and T.dtype == torch.float64
    T_np = g.se2(*xi.numpy().T)
    np.testing.assert_allclose(T.numpy(), T_np, atol=1e-12)
    np.testing.assert_allclose(se2_inverse(T).numpy(), g.se2_inverse(T_np), atol=1e-12)
    np.testing.assert_allclose(se2_xyt(T).numpy(), g.se2_xyt(T_np), atol=1e-12)
    assert se2_theta(T).shape == (batch,)
    np.testing.assert_allclose(se2_matrix(T[:, :2, :2], T[:, :2, 2]).numpy(), T_np, atol=1e-12)


@pytest.mark.parametrize("batch", [1, 5])
def test_compose_with_inverse_is_identity_and_xyt_round_trips(batch):
    T = se2_from_xyt(_xyt(batch, seed=11))
    eye = torch.eye(3, dtype=T.dtype).expand(batch, 3, 3)
    torch.testing.assert_close(T @ se2_inverse(T), eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(se2_inverse(T) @ T, eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(se2_inverse(se2_inverse(T)), T, atol=1e-12, rtol=0)
    torch.testing.assert_close(se2_from_xyt(se2_xyt(T)), T, atol=1e-12, rtol=0)


def test_inverse_gives_the_pose_of_i_seen_from_j():
    T_wi, T_wj = g.se2(1.0, 2.0, 0.3), g.se2(-0.5, 4.0, -1.2)
    T_ij = torch.as_tensor(g.se2_relative(T_wi, T_wj))[None]
    np.testing.assert_allclose(se2_inverse(T_ij)[0].numpy(), g.se2_relative(T_wj, T_wi), atol=1e-12)


def test_keeps_dtype_and_device_of_its_input():
    T = se2_from_xyt(_xyt(2).float())
    assert se2_inverse(T).dtype == torch.float32 and se2_matrix(T[:, :2, :2], T[:, :2, 2]).dtype == torch.float32


def test_wrap_angle_lands_in_minus_pi_to_pi_and_keeps_the_angle():
    theta = torch.tensor([0.0, 0.5, np.pi - 1e-6, np.pi + 0.25, -np.pi - 0.25, 7.0, -13.0], dtype=torch.float64)
    w = wrap_angle(theta)
    assert w.shape == theta.shape
    assert bool(((w > -np.pi) & (w <= np.pi)).all())
    np.testing.assert_allclose(np.cos(w.numpy()), np.cos(theta.numpy()), atol=1e-12)
    np.testing.assert_allclose(np.sin(w.numpy()), np.sin(theta.numpy()), atol=1e-12)
    np.testing.assert_allclose(w[:3].numpy(), theta[:3].numpy(), atol=1e-12)


def test_gradients_of_the_builders_and_read_outs():
    xi = _xyt(3, seed=5).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: se2_inverse(se2_from_xyt(x)), (xi,))
    assert torch.autograd.gradcheck(lambda x: se2_xyt(se2_from_xyt(x)), (xi,))
    assert torch.autograd.gradcheck(wrap_angle, ((3 * xi[:, 2].detach()).requires_grad_(True),))
