"""mono-ground: plane-scale geometry on exact synthetic matches, rendered pairs (motion and metric
scale, a camera pitched off its calibration), failure flags, the scale gate, and the KITTI 06 snippet."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bevfg.frontends import FrameCode, FrontEnd, make_frontend
from bevfg.frontends.lane import ground_points, in_lane
from bevfg.frontends.mono_ground import MonoGroundFrontEnd
from bevfg.frontends.plane_scale import fit_road_motion, ground_normal
from bevfg.frontends.two_view import body_motion, essential_motion, sampson_px
from bevfg.geometry import pitched, se2, se2_to_se3, se2_xyt, se3_inverse, se3_relative, se3_to_se2
from bevfg.types import MatchFailure
from tests.bevfg.frontends import synth
from tests.bevfg.frontends.conftest import MOTIONS


def _project(cam, T_wb, pts_w):
    """Pixels (N, 2) and depths (N,) of world points (N, 3) seen from body pose T_wb (3, 3)."""
    T_cw = se3_inverse(se2_to_se3(T_wb) @ cam.T_body_cam)
    p = pts_w @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = p @ cam.K.T
    return uv[:, :2] / uv[:, 2:3], p[:, 2]


def _scene(rng, n_road=300, n_off=300):
    """Road points (z = 0, 4..25 m ahead, ±4 m), a car's back in the lane (x = 9 m) and roadside walls."""
    road = np.c_[rng.uniform(4, 25, n_road), rng.uniform(-4, 4, n_road), np.zeros(n_road)]
    car = np.c_[np.full(60, 9.0), rng.uniform(-0.9, 0.9, 60), rng.uniform(0.1, 1.4, 60)]
    walls = np.c_[rng.uniform(5, 40, n_off), rng.choice([-9.0, 9.0], n_off), rng.uniform(0, 5, n_off)]
    return np.r_[road, car, walls]


@pytest.mark.parametrize("motion", [(1.2, 0.02, np.radians(1.0)), (0.6, -0.05, np.radians(-4.0))])
def test_plane_scale_known_answer(motion):
    # Exact projections (0.2 px noise) of a known SE(2) motion: motion and metric scale recovered.
    rng = np.random.default_rng(1)
    cam = synth.test_camera(width=1226, height=370, f=707.0, T_body_cam=pitched(synth.T_BODY_CAM_FORWARD, 0.02))
    pts = _scene(rng)
    T = se2(*motion)
    uv0, _z0 = _project(cam, np.eye(3), pts)
    uv1, _z1 = _project(cam, T, pts)
    uv0 = uv0 + rng.normal(0, 0.2, uv0.shape)
    uv1 = uv1 + rng.normal(0, 0.2, uv1.shape)
    R, t, inl = essential_motion(uv0, uv1, cam.K)
    Kinv = np.linalg.inv(cam.K)
    x0 = (np.c_[uv0, np.ones(len(uv0))] @ Kinv.T)[:, :2]
    x1 = (np.c_[uv1, np.ones(len(uv1))] @ Kinv.T)[:, :2]
    n0, h = ground_normal(cam.T_body_cam)
    cand = np.ones(len(pts), bool)
    cand[300 + 60 :] = False  # road corridor: the road and the car (an outlier plane)
    fit = fit_road_motion((x0[cand], x1[cand]), (x0[~cand & inl], x1[~cand & inl]), R, t, 707.0, n0, h)
    assert fit is not None
    true_s = np.linalg.norm(se3_relative(cam.T_body_cam, se2_to_se3(T) @ cam.T_body_cam)[:3, 3])
    assert fit.scale == pytest.approx(true_s, rel=0.01)
    assert fit.inliers[:300].mean() > 0.95 and fit.inliers[300:].mean() < 0.2  # the car is not road
    assert abs(fit.scale - true_s) < 4 * fit.sigma + 0.002  # its sigma is not absurdly small
    est = se2_xyt(body_motion(fit.R, fit.t, fit.scale, cam.T_body_cam))
    np.testing.assert_allclose(est[:2], motion[:2], atol=0.02)
    assert abs(np.degrees(est[2] - motion[2])) < 0.05


def test_joint_fit_jacobians_match_central_differences():
    # The Gauss-Newton's analytic Jacobians against central differences of the residuals themselves.
    from bevfg.frontends import plane_scale as ps
    from bevfg.frontends.two_view import sampson_jacobian
    from bevfg.geometry import so3_exp

    rng = np.random.default_rng(3)
    R, t = so3_exp(np.array([0.01, 0.05, -0.02])), np.array([0.1, -0.05, -1.0]) / np.sqrt(1.0125)
    m, n0 = np.array([0.0, 0.7, 0.05]), np.array([0.0, 1.0, 0.02]) / np.sqrt(1.0004)
    road = (rng.uniform(-0.5, 0.5, (40, 2)), rng.uniform(-0.5, 0.5, (40, 2)))
    epi = (rng.uniform(-0.5, 0.5, (30, 2)), rng.uniform(-0.5, 0.5, (30, 2)))
    eps = 1e-6
    cols = [
        (np.r_[ps._joint_residuals(d, R, t, m, road, epi, 700.0, n0, 0.01)]
         - np.r_[ps._joint_residuals(-d, R, t, m, road, epi, 700.0, n0, 0.01)]) / (2 * eps)
        for d in eps * np.eye(8)
    ]  # fmt: skip
    numeric = np.stack(cols, axis=1)
    Jr, Je, Jt = (
        ps._road_jacobian(R, t, m, *road, 700.0)[1],
        sampson_jacobian(R, t, *epi, 700.0)[1],
        ps._tilt_jacobian(m, n0, 0.01)[1],
    )
    analytic = np.r_[Jr, np.c_[Je, np.zeros((30, 3))], Jt]
    np.testing.assert_allclose(analytic, numeric, atol=1e-5 * np.abs(numeric).max())


def test_road_fit_refuses_without_road():
    rng = np.random.default_rng(2)
    x = rng.uniform(-0.5, 0.5, (10, 2))
    n0, h = ground_normal(synth.T_BODY_CAM_FORWARD)
    assert fit_road_motion((x, x), (x, x), np.eye(3), np.array([0, 0, -1.0]), 700.0, n0, h) is None


def test_ground_points_invert_the_projection(camera):
    pts = np.c_[np.random.default_rng(3).uniform(4, 20, (50, 1)), np.random.default_rng(4).uniform(-3, 3, (50, 1))]
    uv, _ = _project(camera, np.eye(3), np.c_[pts, np.zeros(50)])
    xy, down = ground_points(camera, uv)
    assert down.all() and np.allclose(xy, pts, atol=1e-9)
    _, up = ground_points(camera, np.array([[camera.width / 2, 0.0]]))  # above the horizon
    assert not up.any()


def test_in_lane_follows_the_turn_by_hand():
    x_range = (3.0, 20.0)
    # A left turn of radius 10 m: 30 degrees along it lies (10 sin 30, 10 (1 - cos 30)) = (5, 1.34),
    # 5.24 m of arc ahead; the straight lane (1 m either side) misses it, the bent one holds it.
    on_arc = np.array([[5.0, 10 * (1 - np.cos(np.radians(30)))]])
    assert not in_lane(on_arc, x_range, 1.0)[0] and in_lane(on_arc, x_range, 1.0, 0.1)[0]
    assert not in_lane(on_arc * [1, -1], x_range, 1.0, 0.1)[0]  # the mirror point: off a left turn's lane
    assert in_lane(on_arc * [1, -1], x_range, 1.0, -0.1)[0]  # on a right turn's
    # 0.9 m outside the circle, 30 degrees along: in a lane of 1 m, not of 0.8 m.
    out = np.array([[10.9 * np.sin(np.radians(30)), 10 - 10.9 * np.cos(np.radians(30))]])
    assert in_lane(out, x_range, 1.0, 0.1)[0] and not in_lane(out, x_range, 0.8, 0.1)[0]
    # Arc length, not x, bounds it: 120 degrees along (20.9 m of arc) is beyond 20 m.
    far = np.array([[10 * np.sin(np.radians(120)), 10 * (1 - np.cos(np.radians(120)))]])
    assert not in_lane(far, x_range, 1.0, 0.1)[0] and in_lane(far, (3.0, 21.0), 1.0, 0.1)[0]
    assert not in_lane(np.array([[2.0, 0.0]]), x_range, 1.0, 0.1)[0]  # nearer than 3 m


def test_registered_and_protocol(camera):
    fe = make_frontend("mono-ground", camera=camera)
    assert isinstance(fe, (FrontEnd, MonoGroundFrontEnd))
    assert fe.metric_scale and fe.has_covariance and not fe.needs_attitude


def test_rendered_pair_metric(pairs, camera):
    # Textured ground and walls rendered from known poses: metric motion from images alone.
    im0, im1, T = pairs["left"]
    fe = MonoGroundFrontEnd(camera)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.ok, rel.failure
    est, true = se2_xyt(rel.T_ij), se2_xyt(T)
    # 5 %: the 512x192 render resolves its road texture poorly (the exact-match test above holds 1 %).
    assert np.hypot(*(est[:2] - true[:2])) < 0.05 * np.hypot(*true[:2])
    assert abs(np.degrees(est[2] - true[2])) < 0.3
    assert rel.diagnostics["scale_source"] == 1.0
    assert np.all(np.linalg.eigvalsh(rel.cov) > 0)


def test_no_road_scale_no_speed_fails(pairs, camera):
    # 2.5 m and 5° in one pair: the near road leaves the view and the rest is too foreshortened to
    # track, and with no speed yet there is nothing to scale by: a failure, not a unit-less pose.
    im0, im1, _ = pairs["right"]
    fe = MonoGroundFrontEnd(camera)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.diagnostics["n_essential_inliers"] > 100 and rel.diagnostics.get("plane_inliers", 0) < 15
    assert not rel.ok and rel.failure is MatchFailure.TOO_FEW_INLIERS


def test_pitched_camera_scale(tex, camera):
    # The camera looks 1° further down than its calibration says: the road's own tilt keeps the scale.
    true = synth.test_camera(T_body_cam=pitched(camera.T_body_cam, np.radians(1.0)))
    T = se2(*MOTIONS["left"])
    im0, im1 = synth.render(true, np.eye(3), tex), synth.render(true, T, tex)
    fe = MonoGroundFrontEnd(camera, tilt_sigma_deg=2.0)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.ok
    assert np.hypot(*se2_xyt(rel.T_ij)[:2]) == pytest.approx(np.hypot(*se2_xyt(T)[:2]), rel=0.05)
    assert 0.3 < rel.diagnostics["road_tilt_deg"] < 1.7


def test_no_motion_and_blank_fail_clearly(pairs, camera):
    im0 = pairs["left"][0]
    fe = MonoGroundFrontEnd(camera)
    still = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im0, 1, 0.1))
    assert not still.ok and still.failure is MatchFailure.LOW_PARALLAX
    assert np.array_equal(still.T_ij, np.eye(3)) and still.cov[0, 0] >= 1e4
    blank = np.full_like(im0, 128)
    none = fe.match(fe.encode(blank, 2, 0.2), fe.encode(blank, 3, 0.3))
    assert not none.ok and none.failure is MatchFailure.TOO_FEW_MATCHES


def test_scale_gate_keeps_speed(pairs, camera, monkeypatch):
    # A road scale 3x the running speed is replaced by the prediction, with a wider covariance.
    im0, im1, _ = pairs["left"]
    fe = MonoGroundFrontEnd(camera)
    c = [fe.encode(im, k, 0.1 * k) for k, im in enumerate((im0, im1, im0, im1))]
    first = fe.match(c[0], c[1])
    v = np.hypot(*se2_xyt(first.T_ij)[:2])
    import bevfg.frontends.mono_ground as mg

    real = mg.fit_road_motion

    def tripled(*a, **k):
        fit = real(*a, **k)
        return None if fit is None else type(fit)(**{**fit.__dict__, "scale": 3 * fit.scale})

    monkeypatch.setattr(mg, "fit_road_motion", tripled)
    jump = fe.match(FrameCode(2, 0.2, c[0].data), FrameCode(3, 0.3, c[1].data))
    assert jump.ok and jump.diagnostics["scale_source"] == 2.0
    assert np.hypot(*se2_xyt(jump.T_ij)[:2]) == pytest.approx(v, rel=0.02)
    assert jump.cov[0, 0] > first.cov[0, 0]


def test_skip_edge_from_shared_tracks(tex, camera, monkeypatch):
    # Frames 0, 1, 2 along a known arc: the consecutive pairs track once per frame, and the skip
    # edge (0, 2) takes its correspondences from frame 2's track table (no fresh tracking) —
    # chained tracks that obey the true 0 -> 2 epipolar geometry and give its metric motion.
    T1, T2 = se2(0.5, 0.07, np.radians(1.5)), se2(*MOTIONS["left"])
    ims = [synth.render(camera, T, tex) for T in (np.eye(3), T1, T2)]
    fe = MonoGroundFrontEnd(camera)
    c = [fe.encode(im, k, 0.1 * k) for k, im in enumerate(ims)]
    assert fe.match(c[0], c[1]).ok and fe.match(c[1], c[2]).ok
    assert c[2].data.tracks.column(c[0].data.gray) == 2 and c[2].data.tracks.column(c[1].data.gray) == 1

    def no_fresh(*a, **k):
        raise AssertionError("the skip edge tracked afresh")

    monkeypatch.setattr("bevfg.frontends.mono_ground.klt", no_fresh)
    p0, p2 = fe.correspondences(c[0], c[2])
    monkeypatch.undo()  # the road's re-tracking in match does track
    assert len(p0) > 200
    T_c2_c0 = se3_inverse(se3_relative(camera.T_body_cam, se2_to_se3(T2) @ camera.T_body_cam))  # X_2 = R X_0 + t
    Kinv = np.linalg.inv(camera.K)
    x0, x2 = ((np.c_[p, np.ones(len(p))] @ Kinv.T)[:, :2] for p in (p0, p2))
    t = T_c2_c0[:3, 3] / np.linalg.norm(T_c2_c0[:3, 3])
    d = np.abs(sampson_px(T_c2_c0[:3, :3], t, x0, x2, camera.K[0, 0]))
    assert np.median(d) < 0.3 and np.mean(d < 1.0) > 0.9
    skip = fe.match(c[0], c[2])
    assert skip.ok, skip.failure
    est, true = se2_xyt(skip.T_ij), se2_xyt(T2)
    assert np.hypot(*(est[:2] - true[:2])) < 0.05 * np.hypot(*true[:2])
    assert abs(np.degrees(est[2] - true[2])) < 0.3


def test_near_marks_pixels_close_to_tracks():
    # Corners within ~radius of a track are not added again; those well away are.
    from bevfg.frontends.tracks import near

    q = np.array([[100.0, 50.0], [300.5, 120.2]])
    p = np.array([[101.0, 51.0], [103.0, 50.0], [300.0, 117.0], [120.0, 50.0], [300.0, 140.0], [0.0, 0.0]])
    np.testing.assert_array_equal(near(p, q, (192, 512), 8), [True, True, True, False, False, False])


def test_bad_input(camera):
    fe = MonoGroundFrontEnd(camera)
    with pytest.raises(Exception, match="image is"):
        fe.encode(np.zeros((10, 10, 3), np.uint8), 0, 0.0)
    below = synth.test_camera(T_body_cam=np.eye(4))
    with pytest.raises(Exception, match="above the ground"):
        MonoGroundFrontEnd(below)


@pytest.mark.slow
def test_kitti06_snippet_consecutive(kitti06_snippet):
    # 10 real frames: consecutive steps' total length within 6 % and heading within 1° of GT.
    from bevfg.data.detect import open_sequence

    with pytest.warns(UserWarning):
        seq = open_sequence(kitti06_snippet)
    fe = MonoGroundFrontEnd(seq.camera)
    codes = [fe.encode(seq.image(k), k, float(seq.stamps[k])) for k in range(10)]
    est = gt = 0.0
    yaw = gyaw = 0.0
    for a, b in itertools.pairwise(codes):
        rel = fe.match(a, b)
        assert rel.ok, rel.failure
        g = se2_xyt(se3_to_se2(se3_relative(seq.gt_poses[a.k], seq.gt_poses[b.k])))
        e = se2_xyt(rel.T_ij)
        est += np.hypot(*e[:2])
        gt += np.hypot(*g[:2])
        yaw += e[2]
        gyaw += g[2]
    assert est / gt == pytest.approx(1.0, abs=0.06)
    assert abs(np.degrees(yaw - gyaw)) < 1.0
