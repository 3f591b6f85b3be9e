"""The devkit's 3-D protocol on real 3-D ground truth, against a literal port of the devkit.

The port below follows the KITTI odometry devkit's ``evaluate_odometry.cpp`` line by line
(``trajectoryDistances``, ``lastFrameFromSegmentLength``, ``rotationError``,
``translationError``, ``calcSequenceErrors`` with ``step_size = 10``), on plain Python lists
and loops, sharing nothing with ``bevfg.eval``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bevfg.eval import evaluate, rte_rre
from bevfg.eval.evaluate import PROTOCOL_3D, PROTOCOL_PLANAR_GT, embed_on_ground_plane
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, se2, se2_exp, se3_inverse, se3_to_se2
from bevfg.io import read_kitti_poses
from bevfg.types import Trajectory

DEVKIT_LENGTHS = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0]


# ----------------------------------------------------------------------- the devkit, ported


def _trajectory_distances(poses):
    dist = [0.0]
    for i in range(1, len(poses)):
        P1, P2 = poses[i - 1], poses[i]
        dx, dy, dz = P1[0][3] - P2[0][3], P1[1][3] - P2[1][3], P1[2][3] - P2[2][3]
        dist.append(dist[i - 1] + math.sqrt(dx * dx + dy * dy + dz * dz))
    return dist


def _last_frame_from_segment_length(dist, first_frame, length):
    for i in range(first_frame, len(dist)):
        if dist[i] > dist[first_frame] + length:
            return i
    return -1


def _rotation_error(pose_error):
    a, b, c = pose_error[0][0], pose_error[1][1], pose_error[2][2]
    d = 0.5 * (a + b + c - 1.0)
    return math.acos(max(min(d, 1.0), -1.0))


def _translation_error(pose_error):
    dx, dy, dz = pose_error[0][3], pose_error[1][3], pose_error[2][3]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def devkit_errors(poses_gt, poses_result, lengths=DEVKIT_LENGTHS, step_size=10):
    """``calcSequenceErrors``: (mean t_err/len, mean r_err/len) in (m/m, rad/m) over all segments."""
    inv = np.linalg.inv  # the devkit's Matrix::inv, a general inverse
    dist = _trajectory_distances(poses_gt)
    t_errs, r_errs = [], []
    for first_frame in range(0, len(poses_gt), step_size):
        for length in lengths:
            last_frame = _last_frame_from_segment_length(dist, first_frame, length)
            if last_frame == -1:
                continue
            pose_delta_gt = inv(poses_gt[first_frame]) @ poses_gt[last_frame]
            pose_delta_result = inv(poses_result[first_frame]) @ poses_result[last_frame]
            pose_error = inv(pose_delta_result) @ pose_delta_gt
            r_errs.append(_rotation_error(pose_error) / length)
            t_errs.append(_translation_error(pose_error) / length)
    return sum(t_errs) / len(t_errs), sum(r_errs) / len(r_errs)


def _pct_deg(t, r):
    """Devkit units (m/m, rad/m) -> (%, deg/100 m)."""
    return t * 100.0, r * 180.0 / math.pi * 100.0


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def kitti02(shared_data):
    """The first 1201 camera-0 poses of KITTI 02 (about 1.3 km, climbing and turning)."""
    return read_kitti_poses(shared_data / "kitti_gt" / "02.txt")[:1201]


def _planar_estimate(T_wb: np.ndarray, seed: int) -> np.ndarray:
    """A planar method's output: the ground truth's SE(2) steps with noise and a 3 % scale error,
    chained from the identity -> (N, 3, 3)."""
    rng = np.random.default_rng(seed)
    G = se3_to_se2(T_wb)
    steps = np.linalg.inv(G[:-1]) @ G[1:]
    steps = steps @ se2_exp(rng.normal(size=(len(steps), 3)) * [0.02, 0.01, 2e-3])
    steps[:, :2, 2] *= 1.03
    out = [np.eye(3)]
    for s in steps:
        out.append(out[-1] @ s)
    return np.array(out)


# -------------------------------------------------------------------------------- tests


def test_3d_protocol_matches_the_devkit_port_on_kitti02(kitti02):
    T_wb = camera_to_body(kitti02)
    gt = Trajectory(np.arange(len(T_wb)) * 0.1, T_wb)
    est = Trajectory(gt.stamps, _planar_estimate(T_wb, seed=0))
    # on camera-0 poses, as the devkit scores KITTI: the ground-truth file itself, and the planar
    # body motion embedded on the first frame's ground plane seen from the camera 1.65 m above it
    r = evaluate(gt, est, T_body_cam=T_BODY_CAM_FORWARD)
    assert r.protocol == PROTOCOL_3D and r.camera_frame
    assert r.lengths_source == "kitti" and r.lengths_m == tuple(DEVKIT_LENGTHS)
    E = embed_on_ground_plane(est, T_wb[0]).poses
    E_c = se3_inverse(T_BODY_CAM_FORWARD) @ E @ T_BODY_CAM_FORWARD
    rte, rre = _pct_deg(*devkit_errors(list(kitti02), list(E_c)))
    assert r.rte == pytest.approx(rte, rel=1e-9)
    assert r.rre == pytest.approx(rre, rel=1e-6)  # arccos vs atan2 of the same angle
    # on body poses (no mount given): the devkit on the body poses; the rotation errors are the
    # camera's, translation errors differ by |(I - R_err) t_bc| and the segments by the paths
    b = evaluate(gt, est)
    assert not b.camera_frame
    rte_b, rre_b = _pct_deg(*devkit_errors(list(T_wb), list(E)))
    assert b.rte == pytest.approx(rte_b, rel=1e-10) and b.rre == pytest.approx(rre_b, rel=1e-6)
    assert b.rte == pytest.approx(r.rte, rel=0.01) and b.rre == pytest.approx(r.rre, rel=0.01)
    # the planar figures beside them are lower: the climb and the banking are no error in the plane
    assert r.rte2d is not None and r.rte2d.rte_pct < r.rte - 0.1
    assert r.row()["rte2d_pct"] == r.rte2d.rte_pct
    assert "on camera poses" in r.to_dict()["protocol_text"]


def test_a_perfect_planar_estimate_scores_the_3d_error_it_cannot_see(kitti02):
    T_wb = camera_to_body(kitti02)
    gt = Trajectory(np.arange(len(T_wb)) * 0.1, T_wb)
    est = Trajectory(gt.stamps, se3_to_se2(T_wb))  # exact in the plane
    r = evaluate(gt, est, T_body_cam=T_BODY_CAM_FORWARD)
    E_c = se3_inverse(T_BODY_CAM_FORWARD) @ embed_on_ground_plane(est, T_wb[0]).poses @ T_BODY_CAM_FORWARD
    rte, _ = _pct_deg(*devkit_errors(list(kitti02), list(E_c)))
    assert r.rte == pytest.approx(rte, rel=1e-9) and r.rte > 1.0  # a planar method's floor here
    assert r.rte2d.rte_pct < 1e-9 and r.ate_se2.rmse < 1e-6


def test_strided_3d_protocol_matches_the_port(kitti02):
    """Every 3rd frame: the devkit's step of 10 counts poses of the associated trajectory."""
    T_wb = camera_to_body(kitti02)[::3]
    gt = Trajectory(np.arange(len(T_wb)) * 0.3, T_wb)
    est = Trajectory(gt.stamps, _planar_estimate(T_wb, seed=1))
    r = evaluate(gt, est, lengths=[50, 100, 200])
    rte, _ = _pct_deg(*devkit_errors(list(T_wb), list(embed_on_ground_plane(est, T_wb[0]).poses), [50, 100, 200]))
    assert r.rte == pytest.approx(rte, rel=1e-10)


def test_hand_computed_slope():
    """A road climbing at alpha: ground truth moves L along the slope, a planar method that
    sees the horizontal motion (L cos alpha) embedded on the first frame's (sloped) ground
    plane errs by L (1 - cos alpha): RTE = 100 (1 - cos alpha) %, RRE = 0; planar RTE = 0."""
    alpha, n = np.radians(5.0), 301
    s = np.arange(n, dtype=float)  # metres along the slope
    T = np.repeat(np.eye(4)[None], n, axis=0)
    c, si = np.cos(alpha), np.sin(alpha)
    T[:, :3, :3] = [[c, 0.0, -si], [0.0, 1.0, 0.0], [si, 0.0, c]]  # nose up: body x along the slope
    T[:, 0, 3], T[:, 2, 3] = s * c, s * si
    gt = Trajectory(s * 0.1, T)
    est = Trajectory(gt.stamps, se2(s * c, 0.0, 0.0))
    r = evaluate(gt, est, lengths=[10.5, 50.5, 100.5])  # half metres: each segment is a whole
    assert r.protocol == PROTOCOL_3D  # number of 1 m steps longer than its length, l - f metres
    seg = r.rte3d
    np.testing.assert_array_equal(seg.last - seg.first, np.ceil(seg.seg_length))
    np.testing.assert_allclose(seg.t_err, (seg.last - seg.first) * (1.0 - c), rtol=1e-9)
    assert r.rte == pytest.approx(100.0 * (1.0 - c) * np.mean(np.ceil(seg.seg_length) / seg.seg_length), rel=1e-9)
    assert r.rre == pytest.approx(0.0, abs=1e-9)
    assert r.rte2d.rte_pct == pytest.approx(0.0, abs=1e-9)
    # the same through rte_rre on the embedded poses, and on the estimate lifted to z = 0 (the
    # devkit is invariant to where the estimate starts)
    E = embed_on_ground_plane(est, T[0]).poses
    np.testing.assert_allclose(E[:, :3, :3], T[:, :3, :3], atol=1e-12)  # moves in the slope's plane
    assert rte_rre(T, E, lengths=[10.5, 50.5, 100.5]).rte_pct == pytest.approx(r.rte, rel=1e-12)


def test_planar_ground_truth_is_labelled_as_such():
    n = 300
    G = se2(np.arange(n, dtype=float), 0.0, 0.0)
    gt = Trajectory(np.arange(n) * 0.1, G)
    est = Trajectory(gt.stamps, se2(np.arange(n) * 1.02, 0.0, 0.0))
    r = evaluate(gt, est)
    assert r.protocol == PROTOCOL_PLANAR_GT and r.rte == pytest.approx(r.rte2d.rte_pct, rel=1e-12)
    assert "ground truth is planar" in r.to_dict()["protocol_text"]
