"""Shared reader helpers: timestamp association, Euler convention, crops, the Sequence container."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg import geometry as g
from bevfg.data import Preprocess, associate_nearest, crop_camera, rotate_camera_90
from bevfg.data.frames import frd_to_flu, xyzrpy_to_se3
from bevfg.geometry import euler_zyx
from bevfg.types import Camera
from tests.conftest import project_body_point


def test_associate_nearest_with_tolerance():
    ref = np.array([0.0, 1.0, 2.0, 10.0])
    idx, ok = associate_nearest([-0.05, 0.4, 0.6, 1.5, 5.0, 10.2, 11.0], ref, 0.5)
    np.testing.assert_array_equal(idx, [0, 0, 1, 1, -1, 3, -1])
    np.testing.assert_array_equal(ok, [True, True, True, True, False, True, False])
    # tolerance is inclusive and explicit
    assert associate_nearest([0.5], ref, 0.5)[1][0]
    assert not associate_nearest([0.5], ref, 0.49)[1][0]
    idx, ok = associate_nearest([3.0], np.array([3.2]), 0.25)
    assert idx[0] == 0 and ok[0]
    assert not associate_nearest([1.0], np.array([]), 1.0)[1].any()
    with pytest.raises(ValueError, match="sorted"):
        associate_nearest([1.0], np.array([2.0, 1.0]), 0.1)
    with pytest.raises(ValueError, match="tolerance"):
        associate_nearest([1.0], ref, -1)


def test_euler_zyx_matches_composition():
    r, p, y = 0.3, -0.2, 1.1
    Rx = g.so3_exp([r, 0, 0])
    Ry = g.so3_exp([0, p, 0])
    Rz = g.so3_exp([0, 0, y])
    np.testing.assert_allclose(euler_zyx(r, p, y), Rz @ Ry @ Rx, atol=1e-12)
    T = xyzrpy_to_se3([1, 2, 3, 10, 20, 30], degrees=True)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(T[:3, :3], euler_zyx(*np.deg2rad([10, 20, 30])), atol=1e-12)


def test_frd_to_flu_known_motion():
    """1 m forward and 2 m right with a 0.3 rad right turn (FRD) = x 1, y -2, yaw -0.3 (FLU)."""
    T = xyzrpy_to_se3([1.0, 2.0, 0.0, 0.0, 0.0, 0.3])
    xyt = g.se2_xyt(g.se3_to_se2(frd_to_flu(T)))
    np.testing.assert_allclose(xyt, [1.0, -2.0, -0.3], atol=1e-12)
    # body height: the body origin sits below; a level motion keeps z.
    Th = frd_to_flu(T, 1.5)
    assert Th[2, 3] == pytest.approx(-1.5)


def test_crop_and_resize_cameras():
    cam = Camera(np.array([[100.0, 0, 50], [0, 90, 40], [0, 0, 1]]), g.T_BODY_CAM_FORWARD, 100, 80)
    c = crop_camera(cam, 10, 20, 60, 40)
    np.testing.assert_allclose(c.K, [[100, 0, 40], [0, 90, 20], [0, 0, 1]])
    assert (c.width, c.height) == (60, 40)
    pre = Preprocess(crop=(10, 20, 60, 40), resize=(30, 20))
    c2 = pre.camera(cam)
    assert (c2.width, c2.height) == (30, 20) and c2.K[0, 0] == pytest.approx(50)
    img = np.arange(80 * 100 * 3, dtype=np.uint8).reshape(80, 100, 3)
    assert pre.apply(img).shape == (20, 30, 3)
    with pytest.raises(ValueError):
        crop_camera(cam, 50, 0, 60, 40)


@pytest.mark.parametrize("clockwise", [True, False])
def test_rotate_camera_projection(clockwise):
    """A point projects to the rotated pixel of its unrotated projection."""
    K = np.array([[120.0, 0, 61.5], [0, 110.0, 40.2], [0, 0, 1]])
    cam = Camera(K, g.T_BODY_CAM_FORWARD, 128, 96)
    rot = rotate_camera_90(cam, clockwise)
    assert (rot.width, rot.height) == (96, 128)
    p_body = np.array([8.0, 1.3, 0.4, 1.0])

    u, v = project_body_point(cam, p_body)
    expect = [cam.height - 1 - v, u] if clockwise else [v, cam.width - 1 - u]
    np.testing.assert_allclose(project_body_point(rot, p_body), expect, atol=1e-9, err_msg=f"clockwise={clockwise}")
