"""classic: body-frame conversion, rendered pairs (rotation and translation direction),
triangulated relative scale along a short rendered sequence, bad input, KITTI end to end."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from bevfg.frontends import FrontEnd
from bevfg.frontends.classic import ClassicFrontEnd, camera_motion_to_body
from bevfg.geometry import T_BODY_CAM_FORWARD, se2, se2_xyt, se3_inverse, se3_to_se2
from bevfg.types import MatchFailure
from tests.bevfg.frontends import synth
from tests.bevfg.frontends.conftest import MOTIONS


def test_camera_motion_to_body_known_answer():
    # Body moves 1 m forward and turns 10° left: T_ij in the body frame.
    T_ij = np.eye(4)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    T_ij[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T_ij[0, 3] = 1.0
    T_bc = T_BODY_CAM_FORWARD
    T_ci_cj = se3_inverse(T_bc) @ T_ij @ T_bc  # the camera's own relative pose
    T_cj_ci = se3_inverse(T_ci_cj)  # what recoverPose returns: x_cj = R x_ci + t
    out = camera_motion_to_body(T_cj_ci[:3, :3], T_cj_ci[:3, 3], T_bc)
    np.testing.assert_allclose(out, T_ij, atol=1e-12)


def test_frontend_protocol(camera):
    fe = ClassicFrontEnd(camera)
    assert isinstance(fe, FrontEnd)
    assert not fe.metric_scale and not fe.has_covariance and fe.name == "classic"


# (yaw tolerance deg, direction tolerance deg): ORB keypoints are less precise than KLT tracks.
TOL = {"klt": (0.5, 3.0), "orb": (1.0, 5.0)}


@pytest.mark.parametrize("features", ["klt", "orb"])
@pytest.mark.parametrize("name", list(MOTIONS))
def test_classic_recovers_rotation_and_translation_direction(camera, pairs, name, features):
    im0, im1, T01 = pairs[name]
    fe = ClassicFrontEnd(camera, features=features, scale="unit")
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.ok and rel.cov is None
    x, y, th = se2_xyt(rel.T_ij)
    true = se2_xyt(T01)
    case = f"{name}/{features}"
    assert np.sign(th) == np.sign(true[2]), f"{case}: yaw {np.degrees(th):.2f}° has the wrong sign"
    tol_yaw, tol_dir = TOL[features]
    assert abs(th - true[2]) < np.radians(tol_yaw), f"{case}: yaw {np.degrees(th):.2f}° vs {np.degrees(true[2]):.2f}°"
    assert np.hypot(x, y) == pytest.approx(1.0, abs=1e-9)  # unit policy
    d_true = true[:2] / np.linalg.norm(true[:2])
    angle = np.degrees(np.arccos(np.clip(np.dot([x, y], d_true), -1, 1)))
    assert angle < tol_dir, f"{case}: translation direction off by {angle:.2f}°"


def test_classic_triangulated_scale_is_consistent(camera, tex):
    """Constant speed (1 m per frame, gentle turn): every edge has the first edge's scale."""
    step = se2(1.0, 0.0, np.radians(1.0))
    poses = [np.linalg.matrix_power(step, k) for k in range(4)]
    fe = ClassicFrontEnd(camera)
    codes = [fe.encode(synth.render(camera, P, tex), k, 0.1 * k) for k, P in enumerate(poses)]
    lengths = {}
    for k in range(1, 4):  # the pipeline's order: (k-1, k) first, then the skip edges
        for i in range(k - 1, max(k - 3, 0) - 1, -1):
            rel = fe.match(codes[i], codes[k])
            assert rel.ok, (i, k, rel.diagnostics)
            lengths[(i, k)] = np.linalg.norm(rel.T_ij[:2, 2])
            if (i, k) != (0, 1):
                assert rel.diagnostics["scale_source"] == 1.0, (i, k)
    unit = lengths[(0, 1)]
    for (i, k), L in lengths.items():
        true = np.linalg.norm(se2_xyt(np.linalg.inv(poses[i]) @ poses[k])[:2])
        assert L / unit == pytest.approx(true, rel=0.08), f"edge ({i}, {k}): {L / unit:.3f} steps, true {true:.3f}"


@pytest.mark.parametrize("fill", [0, 128])
def test_classic_blank_image_is_not_ok(camera, pairs, fill):
    fe = ClassicFrontEnd(camera)
    blank = np.full((camera.height, camera.width, 3), fill, np.uint8)
    good = fe.encode(pairs["left"][0], 0, 0.0)
    for a, b in ((fe.encode(blank, 1, 0.1), fe.encode(blank, 2, 0.2)), (good, fe.encode(blank, 1, 0.1))):
        rel = fe.match(a, b)
        assert not rel.ok and rel.cov is None
        assert np.allclose(rel.T_ij, np.eye(3)) and rel.failure is not None


def test_classic_static_camera_is_not_ok(camera, pairs):
    im0 = pairs["left"][0]
    fe = ClassicFrontEnd(camera)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im0.copy(), 1, 0.1))
    assert not rel.ok and rel.failure is MatchFailure.LOW_PARALLAX


@pytest.mark.slow
def test_classic_kitti_snippet_end_to_end(kitti06_snippet):
    """Real KITTI 06 frames 0-30 (about 36 m straight): heading and scaled path length."""
    from bevfg.data import open_sequence
    from bevfg.eval import evaluate
    from bevfg.types import Trajectory

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seq = open_sequence(kitti06_snippet)
    n = 31
    fe = ClassicFrontEnd(seq.camera)
    codes = [fe.encode(seq.image(k), k, float(seq.stamps[k])) for k in range(n)]
    T = [np.eye(3)]
    for a, b in itertools.pairwise(codes):
        rel = fe.match(a, b)
        assert rel.ok, rel.diagnostics
        T.append(T[-1] @ rel.T_ij)
    gt = Trajectory(seq.stamps[:n], seq.gt_se2[:n])
    res = evaluate(gt, Trajectory(seq.stamps[:n], np.array(T)), scale_first_m=10, lengths=(10, 20))
    assert res.rte < 10.0, res.row()
    end = se2_xyt(res.est.poses[-1] if res.est.is_se2 else se3_to_se2(res.est.poses[-1]))
    assert abs(end[1]) < 2.0 and end[0] > 30.0
