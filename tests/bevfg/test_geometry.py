"""Property and known-answer tests of the SE(2)/SE(3) conventions module."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bevfg import geometry as g

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6, allow_nan=False)
rotvec_small = st.floats(-1.7, 1.7, allow_nan=False)  # |phi| < ~2.95 < pi


@st.composite
def se2_poses(draw):
    return g.se2(draw(finite), draw(finite), draw(st.floats(-10.0, 10.0, allow_nan=False)))


@st.composite
def se3_poses(draw):
    phi = np.array([draw(rotvec_small) for _ in range(3)])
    t = np.array([draw(finite) for _ in range(3)])
    return g.se3(g.so3_exp(phi), t)


@settings(max_examples=200, deadline=None)
@given(se2_poses())
def test_se2_compose_inverse_is_identity(T):
    np.testing.assert_allclose(g.se2_compose(T, g.se2_inverse(T)), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(g.se2_compose(g.se2_inverse(T), T), np.eye(3), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(finite, finite, angle)
def test_se2_exp_log_round_trip(x, y, th):
    xi = np.array([x, y, th])
    np.testing.assert_allclose(g.se2_log(g.se2_exp(xi)), xi, atol=1e-7)
    T = g.se2(x, y, th)
    np.testing.assert_allclose(g.se2_exp(g.se2_log(T)), T, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(se2_poses(), se2_poses())
def test_se2_relative_compose_round_trip(T_wi, T_wj):
    T_ij = g.se2_relative(T_wi, T_wj)
    np.testing.assert_allclose(g.se2_compose(T_wi, T_ij), T_wj, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(se3_poses())
def test_se3_compose_inverse_is_identity(T):
    np.testing.assert_allclose(g.se3_compose(T, g.se3_inverse(T)), np.eye(4), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(se3_poses())
def test_se3_exp_log_round_trip(T):
    np.testing.assert_allclose(g.se3_exp(g.se3_log(T)), T, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(st.lists(rotvec_small, min_size=3, max_size=3), st.lists(finite, min_size=3, max_size=3))
def test_se3_log_exp_round_trip(phi, rho):
    xi = np.array(rho + phi)
    np.testing.assert_allclose(g.se3_log(g.se3_exp(xi)), xi, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(se3_poses(), se3_poses())
def test_se3_relative_compose_round_trip(T_wi, T_wj):
    np.testing.assert_allclose(T_wi @ g.se3_relative(T_wi, T_wj), T_wj, atol=1e-8)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(th):
    w = g.wrap_angle(th)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(th), atol=1e-6) and np.isclose(np.sin(w), np.sin(th), atol=1e-6)


@pytest.mark.parametrize(
    ("theta", "expected"),
    [(np.pi, -np.pi), (-np.pi, -np.pi), (3 * np.pi, -np.pi), (np.pi - 1e-9, np.pi - 1e-9), (2 * np.pi, 0.0)],
)
def test_wrap_angle_at_pi(theta, expected):
    assert g.wrap_angle(theta) == pytest.approx(expected, abs=1e-12)


def test_so3_log_near_pi():
    for axis in np.eye(3):
        for theta in (np.pi, np.pi - 1e-6):
            R = g.so3_exp(axis * theta)
            np.testing.assert_allclose(g.so3_exp(g.so3_log(R)), R, atol=1e-6)


def test_se2_exp_matches_gtsam():
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(0)
    for xi in rng.normal(size=(20, 3)):
        T = g.se2_exp(xi)
        ref = gtsam.Pose2.Expmap(xi).matrix()
        np.testing.assert_allclose(T, ref, atol=1e-12)
        np.testing.assert_allclose(g.se2_log(T), gtsam.Pose2.Logmap(gtsam.Pose2(*g.se2_xyt(ref))), atol=1e-10)


def test_relative_pose_is_gtsam_between():
    gtsam = pytest.importorskip("gtsam")
    T_wi, T_wj = g.se2(1.0, 2.0, 0.3), g.se2(-0.5, 4.0, 2.0)
    between = gtsam.Pose2(*g.se2_xyt(T_wi)).between(gtsam.Pose2(*g.se2_xyt(T_wj))).matrix()
    np.testing.assert_allclose(g.se2_relative(T_wi, T_wj), between, atol=1e-12)


def test_camera_to_body_forward_motion():
    # Camera moves 1 m along its z (forward) axis and yaws left (about -y_cam).
    T_wc = g.se3(g.so3_exp(np.array([0.0, -0.1, 0.0])), np.array([0.0, 0.0, 1.0]))
    T_b = g.se3_to_se2(g.camera_to_body(T_wc))
    x, y, th = g.se2_xyt(T_b)
    assert x == pytest.approx(1.0) and y == pytest.approx(0.0, abs=1e-12)
    assert th == pytest.approx(0.1)  # left turn = positive yaw about body z (up)
    # Identity stays identity; the camera sits 1.65 m above the body origin.
    np.testing.assert_allclose(g.camera_to_body(np.eye(4)), np.eye(4), atol=1e-12)
    assert g.T_BODY_CAM_FORWARD[2, 3] == pytest.approx(1.65)


def test_camera_to_body_moves_right_is_negative_y():
    T_wc = g.se3(np.eye(3), np.array([2.0, 0.0, 0.0]))  # 2 m to the camera's right
    np.testing.assert_allclose(g.se2_xyt(g.body_from_camera_trajectory(T_wc[None]))[0], [0.0, -2.0, 0.0], atol=1e-12)


def test_transform_points_and_batch_shapes():
    T = g.se2(1.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(g.transform_points(T, np.array([[1.0, 0.0]])), [[1.0, 1.0]], atol=1e-12)
    Ts = g.se2(np.zeros(5), np.arange(5.0), np.linspace(0, 1, 5))
    assert Ts.shape == (5, 3, 3)
    assert g.se2_log(Ts).shape == (5, 3)
    assert g.path_length(Ts)[-1] == pytest.approx(4.0)
    with pytest.raises(ValueError, match="coordinates"):
        g.transform_points(T, np.zeros((2, 3)))
