"""Mirrored training pairs: the flipped image is the camera's view of the reflected world, and the labels follow."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevfg.errors import ConfigError
from bevfg.geometry import se2, se2_xyt
from bevfg.types import Camera
from network.mirror import check_mirror_symmetric, mirror_attitude, mirror_batch, mirror_flags, mirror_se2

# The simulator's camera: centred principal point, on the centre plane, pitched 3 degrees down.
_R = np.array([[0.0, -0.05233596, 0.99862953], [-1.0, 0.0, 0.0], [0.0, -0.99862953, -0.05233596]])
_YAWED = np.array([[np.cos(0.05), -np.sin(0.05), 0.0], [np.sin(0.05), np.cos(0.05), 0.0], [0.0, 0.0, 1.0]])


def _camera(cx=319.5, t_y=0.0, R=_R) -> Camera:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.0, t_y, 1.65]
    K = np.array([[368.1, 0.0, cx], [0.0, 368.1, 95.5], [0.0, 0.0, 1.0]])
    return Camera(K=K, T_body_cam=T, width=640, height=192)


def _pixels(cam: Camera, p_body: np.ndarray) -> np.ndarray:
    T_cb = np.linalg.inv(cam.T_body_cam)
    pc = p_body @ T_cb[:3, :3].T + T_cb[:3, 3]
    uvw = pc @ np.asarray(cam.K).T
    return uvw[:, :2] / uvw[:, 2:]


def test_flipped_pixels_are_the_reflected_world():
    cam = _camera()
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(4, 30, 50), rng.uniform(-6, 6, 50), rng.uniform(-1.6, 2.0, 50)]
    uv, uv_m = _pixels(cam, p), _pixels(cam, p * [1.0, -1.0, 1.0])
    np.testing.assert_allclose(uv_m[:, 0], cam.width - 1 - uv[:, 0], atol=1e-9)  # the flip of pixel columns
    np.testing.assert_allclose(uv_m[:, 1], uv[:, 1], atol=1e-9)
    check_mirror_symmetric(cam, "sim camera")  # accepted


@pytest.mark.parametrize(
    "cam, what",
    [
        (_camera(cx=607.2 * 640 / 1241), "principal point"),  # KITTI's, off the centre column
        (_camera(t_y=0.3), "centre plane"),  # mounted to one side
        (_camera(R=_YAWED @ _R), "centre plane"),  # turned 3 degrees
    ],
)
def test_an_asymmetric_camera_is_refused_with_the_reason(cam, what):
    with pytest.raises(ConfigError, match=what):
        check_mirror_symmetric(cam, "runs/x")


def test_mirrored_steps_negate_lateral_motion_and_yaw_and_compose():
    T1, T2 = se2(1.2, 0.3, 0.1), se2(0.8, -0.2, -0.35)
    np.testing.assert_allclose(se2_xyt(mirror_se2(T1)), [1.2, -0.3, -0.1], atol=1e-12)
    np.testing.assert_allclose(mirror_se2(mirror_se2(T1)), T1, atol=1e-12)
    np.testing.assert_allclose(mirror_se2(T1 @ T2), mirror_se2(T1) @ mirror_se2(T2), atol=1e-12)
    Tt = torch.as_tensor(np.stack([T1, T2]), dtype=torch.float64)
    np.testing.assert_allclose(mirror_se2(Tt).numpy(), np.stack([mirror_se2(T1), mirror_se2(T2)]), atol=1e-12)
    np.testing.assert_allclose(mirror_attitude(np.array([0.02, -0.01])), [0.02, 0.01])


def test_mirror_batch_changes_only_the_flagged_pairs():
    g = torch.Generator().manual_seed(0)
    img_i, img_j = torch.rand(3, 3, 4, 6, generator=g), torch.rand(3, 3, 4, 6, generator=g)
    T = torch.as_tensor(np.stack([se2(1.0, 0.1 * k, 0.05 * k) for k in range(1, 4)]), dtype=torch.float32)
    att, depth = torch.rand(6, 2, generator=g), torch.randint(-1, 5, (6, 2, 3), generator=g)
    flags = np.array([True, False, True])
    a, b, Tm, am, dm = mirror_batch(flags, img_i, img_j, T, att, depth)
    for k, f in enumerate(flags):
        assert torch.equal(a[k], img_i[k].flip(-1) if f else img_i[k])
        assert torch.equal(b[k], img_j[k].flip(-1) if f else img_j[k])
        assert torch.allclose(Tm[k], mirror_se2(T[k]) if f else T[k])
        for row in (k, k + 3):  # frames i then j
            assert torch.equal(am[row], att[row] * torch.tensor([1.0, -1.0]) if f else att[row])
            assert torch.equal(dm[row], depth[row].flip(-1) if f else depth[row])
    assert mirror_batch(flags, img_i, img_j, T)[3:] == (None, None)


def test_mirror_flags_are_reproducible_and_follow_the_probability():
    np.testing.assert_array_equal(mirror_flags(8, 0.5, (7, 1, 2)), mirror_flags(8, 0.5, (7, 1, 2)))
    assert not mirror_flags(100, 0.0, 3).any() and mirror_flags(100, 1.0, 3).all()
    assert 0.4 < mirror_flags(4000, 0.5, 3).mean() < 0.6
    with pytest.raises(ValueError):
        mirror_flags(4, 1.5, 0)
