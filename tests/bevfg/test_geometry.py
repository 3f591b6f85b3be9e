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


def _ground_trajectory(n: int = 300, lateral: float = 10.0) -> np.ndarray:
    """Body poses (n, 4, 4) on the flat ground z = 0 of a level world: a curve with pitch, roll and height
    jitter, the first pose pitched 0.34 deg and rolled -0.23 deg."""
    s = np.linspace(0.0, 1.0, n)
    x, y = 60.0 * s, lateral * np.sin(3.0 * s)
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    k = np.arange(n)
    pitch = 0.003 + 0.003 * np.cos(0.3 * k)
    roll = -0.002 - 0.002 * np.cos(0.2 * k)
    z = 0.01 * np.sin(0.7 * k)
    rot = zip(yaw, pitch, roll, strict=True)
    R = [g.so3_exp([0, 0, a]) @ g.so3_exp([0, b, 0]) @ g.so3_exp([c, 0, 0]) for a, b, c in rot]
    return g.se3(np.array(R), np.c_[x, y, z])


def _level(T: np.ndarray) -> np.ndarray:
    """The pose's ground footprint (x, y, yaw; z = 0) as (4, 4)."""
    return g.se3(g.so3_exp([0.0, 0.0, np.arctan2(T[1, 0], T[0, 0])]), [T[0, 3], T[1, 3], 0.0])


def test_ground_plane_frame_levels_a_trajectory_rebased_on_its_tilted_first_pose():
    T_w = _ground_trajectory()
    rebased = g.se3_inverse(T_w[0]) @ T_w  # the simulator's world: the first body pose, pitched and rolled
    want = g.se3_inverse(_level(T_w[0])) @ T_w  # the same poses over the ground below the first one
    assert np.abs(rebased[:, :3, :3] - want[:, :3, :3]).max() > 4e-3  # the tilt to remove (about 0.3 deg)
    got = g.ground_plane_frame(rebased) @ rebased
    np.testing.assert_allclose(got[:, :3, :3], want[:, :3, :3], atol=1e-4)  # 0.006 deg
    np.testing.assert_allclose(got[:, :3, 3], want[:, :3, 3], atol=2e-3)  # the jitter's own mean
    # the heading of the world's x axis and the SE(2) path are kept
    np.testing.assert_allclose(g.se3_to_se2(got), g.se3_to_se2(rebased), atol=2e-3)


def test_ground_plane_frame_of_a_level_trajectory_is_the_identity():
    T_w = _ground_trajectory()
    T0 = g.se3_inverse(_level(T_w[0])) @ T_w
    np.testing.assert_allclose(g.ground_plane_frame(T0), np.eye(4), atol=2e-3)


def test_ground_plane_frame_of_a_straight_path_keeps_the_tilt_across_it():
    """A straight path tells the pitch along it, not the roll across it: the prior keeps that."""
    T_w = _ground_trajectory(lateral=0.0)
    tilt = g.se3(g.so3_exp([0.004, -0.003, 0.0]), np.zeros(3))  # roll, pitch of the world frame
    T = tilt @ T_w
    got = g.ground_plane_frame(T) @ T
    err = got[:, :3, :3] @ np.swapaxes(T_w[:, :3, :3], 1, 2)  # residual tilt of each pose
    residual = np.array([g.so3_log(e) for e in err])
    np.testing.assert_allclose(residual[:, 1], 0.0, atol=1e-4)  # pitch removed
    np.testing.assert_allclose(residual[:, 0], 0.004, atol=2e-4)  # roll left as it was


def test_ground_plane_frame_needs_three_poses():
    with pytest.raises(ValueError, match="3 finite poses"):
        g.ground_plane_frame(np.tile(np.eye(4), (2, 1, 1)))


def _arc_poses(radius: float, lever: float, arc_m: np.ndarray) -> np.ndarray:
    """Body poses (N, 3, 3) whose rear axle rolls along a circle (left turn for radius > 0),
    the body origin ``lever`` metres ahead of it."""
    psi = arc_m / radius
    rear = np.stack([radius * np.sin(psi), radius * (1 - np.cos(psi))], axis=-1)
    origin = rear + lever * np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    return g.se2(origin[:, 0], origin[:, 1], psi)


@pytest.mark.parametrize("radius", [12.0, -30.0, 400.0])
@pytest.mark.parametrize("lever", [0.0, 1.4])
def test_nonholonomic_step_recovers_the_lateral_motion_of_a_rolling_vehicle(radius, lever):
    poses = _arc_poses(radius, lever, np.array([0.0, 1.5, 4.0, 4.3, -2.0]))
    T = g.se2_relative(poses[:-1], poses[1:])  # forward, long, short and reverse steps
    blanked = T.copy()
    blanked[:, 1, 2] = 0.37  # a wrong lateral estimate
    got = g.nonholonomic_step(blanked, rear_axle_m=lever)
    np.testing.assert_allclose(got, T, atol=1e-12)
    if lever:  # the lever matters: the rear-axle model alone is off by l sin(theta)
        assert np.abs(g.nonholonomic_step(blanked)[:, 1, 2] - T[:, 1, 2]).max() > 0.005


def test_nonholonomic_step_of_straight_motion_has_no_lateral_and_keeps_x_and_yaw():
    T = g.se2(np.array([2.0, -1.0]), np.array([0.3, -0.2]), np.array([0.0, 0.0]))
    got = g.nonholonomic_step(T)
    np.testing.assert_allclose(got[:, 1, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(g.se2_xyt(got)[:, [0, 2]], g.se2_xyt(T)[:, [0, 2]])
    assert g.nonholonomic_step(g.se2(1.0, 0.5, np.pi))[1, 2] == 0.5  # no chord: unchanged
