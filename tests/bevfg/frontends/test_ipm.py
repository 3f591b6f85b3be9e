"""ipm: BEV geometry, weighted Procrustes, RANSAC, covariance, rendered pairs, bad input, KITTI."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

from bevfg.frontends import FrameCode, FrontEnd
from bevfg.frontends.ipm import (
    BevGrid,
    IpmFrontEnd,
    ground_homography,
    ground_point_variance,
    image_to_ground,
    procrustes_covariance,
    ransac_procrustes_2d,
    weighted_procrustes_2d,
)
from bevfg.geometry import path_length, se2, se2_relative, se2_xyt, transform_points
from tests.bevfg.frontends import synth
from tests.bevfg.frontends.conftest import MOTIONS

# ------------------------------------------------------------------ geometry


def test_grid_round_trip_and_orientation():
    g = BevGrid(res=0.1, x_min=2.0, x_max=12.0, y_min=-5.0, y_max=5.0)
    assert g.shape == (100, 100)
    xy = np.array([[2.05, 4.95], [11.95, -4.95], [7.0, 0.3]])
    px = g.to_px(xy)
    np.testing.assert_allclose(g.to_body(px), xy, atol=1e-12)
    # Far-left corner is the top-left pixel centre (0, 0); forward is up, left is left.
    np.testing.assert_allclose(g.to_px([[11.95, 4.95]]), [[0.0, 0.0]], atol=1e-9)
    A = g.A_body_px
    np.testing.assert_allclose((np.column_stack([px, np.ones(3)]) @ A.T)[:, :2], xy, atol=1e-12)


def test_ground_homography_matches_pinhole_projection(camera):
    H = ground_homography(camera)
    xy = np.array([[5.0, 0.0], [10.0, 2.0], [20.0, -3.0]])
    T_cam_body = np.linalg.inv(camera.T_body_cam)
    p_cam = transform_points(T_cam_body, np.column_stack([xy, np.zeros(3)]))
    pix = p_cam @ camera.K.T
    pix = pix[:, :2] / pix[:, 2:]
    h = np.column_stack([xy, np.ones(3)]) @ H.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], pix, atol=1e-9)
    back, ok = image_to_ground(H, pix)
    assert ok.all()
    np.testing.assert_allclose(back, xy, atol=1e-9)


def test_ground_point_variance_grows_with_range(camera):
    H = ground_homography(camera)
    var = ground_point_variance(H, [[5.0, 0.0], [10.0, 0.0], [20.0, 0.0]], sigma_px=1.0)
    # Along the viewing direction the footprint is x^2 / (f h): variance ~ x^4.
    f, h = camera.K[0, 0], 1.65
    expected_along = (np.array([5.0, 10.0, 20.0]) ** 2 / (f * h)) ** 2
    expected_across = (np.array([5.0, 10.0, 20.0]) / f) ** 2
    np.testing.assert_allclose(var, (expected_along + expected_across) / 2, rtol=1e-6)


# ------------------------------------------------------------------ Procrustes


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weighted_procrustes_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-5, 5, (30, 2))
    T_true = se2(*rng.uniform(-1, 1, 3))
    dst = transform_points(T_true, src) + rng.normal(0, 0.3, (30, 2))
    w = rng.uniform(0.1, 3.0, 30)  # non-binary weights: squaring them would change the optimum
    fit = weighted_procrustes_2d(src, dst, w)
    assert fit.ok

    def cost(p):
        return np.sum(w * np.sum((dst - transform_points(se2(*p), src)) ** 2, axis=1))

    best = minimize(cost, se2_xyt(T_true), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
    np.testing.assert_allclose(se2_xyt(fit.T), best.x, atol=1e-5, err_msg=f"seed {seed}")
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
    fit = weighted_procrustes_2d(src, src + 1.0, w)
    assert not fit.ok
    assert np.all(np.isfinite(fit.T))


def test_ransac_rejects_outliers():
    rng = np.random.default_rng(3)
    src = rng.uniform([3, -6], [20, 6], (200, 2))
    T = se2(1.2, -0.1, 0.05)
    dst = transform_points(T, src) + rng.normal(0, 0.02, (200, 2))
    bad = rng.random(200) < 0.4
    dst[bad] += rng.uniform(-3, 3, (bad.sum(), 2))
    rs = ransac_procrustes_2d(src, dst, np.full(200, 0.02**2), rng=np.random.default_rng(0))
    assert rs.ok
    assert np.mean(rs.inliers[~bad]) > 0.95 and np.mean(rs.inliers[bad]) < 0.05
    np.testing.assert_allclose(se2_xyt(rs.T), se2_xyt(T), atol=0.015)


def test_procrustes_covariance_matches_monte_carlo():
    rng = np.random.default_rng(4)
    src = rng.uniform([3, -6], [20, 6], (40, 2))
    sigma = rng.uniform(0.02, 0.1, 40)
    T = se2(1.0, 0.2, 0.03)
    errs = []
    for _ in range(400):
        dst = transform_points(T, src) + rng.normal(0, 1, (40, 2)) * sigma[:, None]
        fit = weighted_procrustes_2d(src, dst, 1 / sigma**2)
        errs.append(se2_xyt(np.linalg.inv(T) @ fit.T))  # local (right) error
    emp = np.cov(np.array(errs).T)
    cov, s2, _ = procrustes_covariance(src, transform_points(T, src), 1 / sigma**2, T, s2_floor=1.0)
    assert s2 == 1.0  # noise-free residuals: the floor
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), np.sqrt(np.diag(emp)), rtol=0.15)


# ------------------------------------------------------------------ front end on rendered pairs


def test_frontend_protocol(camera):
    fe = IpmFrontEnd(camera)
    assert isinstance(fe, FrontEnd)
    assert fe.metric_scale and fe.has_covariance and fe.name == "ipm"


@pytest.mark.parametrize("name", ["left", "right"])
def test_ipm_recovers_known_motion(camera, pairs, name):
    im0, im1, T01 = pairs[name]
    fe = IpmFrontEnd(camera)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.ok and (rel.i, rel.j) == (0, 1)
    err = se2_xyt(np.linalg.inv(T01) @ rel.T_ij)
    assert np.all(np.abs(err[:2]) < 0.03), f"{name}: translation error {err[:2]} m"
    assert abs(err[2]) < np.radians(0.2), f"{name}: yaw error {np.degrees(err[2]):.3f} deg"
    assert abs(rel.diagnostics["pitch_offset_deg"]) < 0.2
    assert rel.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(rel.cov) > 0)
    # The error is plausible under the covariance (not a calibration test: one sample).
    assert err @ np.linalg.solve(rel.cov, err) < 30.0


def test_ipm_reverse_pair_is_the_inverse(camera, pairs):
    im0, im1, T01 = pairs["left"]
    fe = IpmFrontEnd(camera)
    c0, c1 = fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1)
    rel = fe.match(c1, c0)
    assert rel.ok
    np.testing.assert_allclose(se2_xyt(rel.T_ij), se2_xyt(np.linalg.inv(T01)), atol=0.03)


def test_ipm_pitch_refinement_recovers_unmodelled_pitch(camera, pitched_pair):
    im0, im1, T01 = pitched_pair
    refined, fixed = IpmFrontEnd(camera), IpmFrontEnd(camera, refine_pitch=False)
    r = refined.match(refined.encode(im0, 0, 0.0), refined.encode(im1, 1, 0.1))
    f = fixed.match(fixed.encode(im0, 0, 0.0), fixed.encode(im1, 1, 0.1))
    err_r = se2_xyt(np.linalg.inv(T01) @ r.T_ij)
    err_f = se2_xyt(np.linalg.inv(T01) @ f.T_ij)
    assert r.diagnostics["pitch_offset_deg"] == pytest.approx(1.0, abs=0.1)
    assert abs(err_r[0]) < 0.03
    assert err_f[0] > 0.2  # a 1° pitch error stretches the forward motion by ~20 %


def test_ipm_orb_features(camera, pairs):
    # ORB keypoints (detected separately in each BEV, on pyramid levels) are too coarse for
    # the pitch refinement on this pair (it finds 0.4°): test the fixed-pitch solver with them.
    im0, im1, T01 = pairs["left"]
    fe = IpmFrontEnd(camera, features="orb", refine_pitch=False)
    rel = fe.match(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1))
    assert rel.ok
    np.testing.assert_allclose(se2_xyt(rel.T_ij), se2_xyt(T01), atol=0.04)


@pytest.mark.parametrize("fill", [0, 128, 255])
def test_ipm_blank_image_is_not_ok(camera, pairs, fill):
    fe = IpmFrontEnd(camera)
    blank = np.full((camera.height, camera.width, 3), fill, np.uint8)
    good = fe.encode(pairs["left"][0], 0, 0.0)
    for a, b in ((fe.encode(blank, 1, 0.1), fe.encode(blank, 2, 0.2)), (good, fe.encode(blank, 1, 0.1))):
        rel = fe.match(a, b)
        assert not rel.ok
        assert np.all(np.isfinite(rel.T_ij)) and rel.cov is not None and np.all(np.diag(rel.cov) >= 1e2)
        assert rel.diagnostics["fail_code"] > 0


def test_ipm_rejects_wrong_image_size(camera):
    from bevfg.errors import BevfgError

    fe = IpmFrontEnd(camera)
    with pytest.raises(BevfgError, match="camera is"):
        fe.encode(np.zeros((10, 10, 3), np.uint8), 0, 0.0)


def test_ipm_plot_matches(camera, pairs, tmp_path):
    im0, im1, _ = pairs["left"]
    fe = IpmFrontEnd(camera)
    out = fe.plot_matches(fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1), tmp_path / "m.png")
    assert out.is_file() and out.stat().st_size > 1000


def test_registry_drops_model_options_for_training_free_front_ends(camera):
    from bevfg.frontends import make_frontend

    fe = make_frontend("ipm", camera, model="/nonexistent", backend="onnx")  # what bevfg run passes
    assert isinstance(fe, IpmFrontEnd)
    assert isinstance(fe.encode(synth.render(camera, np.eye(3), synth.texture(1, 256)), 0, 0.0), FrameCode)


# ------------------------------------------------------------------ real KITTI snippet


@pytest.mark.slow
def test_ipm_kitti_snippet_path_length(kitti06_snippet):
    """The real 51-frame KITTI 06 snippet: the chained path is metric without any GT scaling."""
    from bevfg.data import open_sequence

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no times.txt in the snippet
        seq = open_sequence(kitti06_snippet)
    fe = IpmFrontEnd(seq.camera)
    codes = [fe.encode(seq.image(k), k, float(seq.stamps[k])) for k in range(len(seq))]
    T = [np.eye(3)]
    step_err = []
    for a, b in itertools.pairwise(codes):
        rel = fe.match(a, b)
        assert rel.ok, f"pair ({a.k}, {b.k}) failed: {rel.diagnostics}"
        T.append(T[-1] @ rel.T_ij)
        step_err.append(se2_xyt(np.linalg.inv(se2_relative(seq.gt_se2[a.k], seq.gt_se2[b.k])) @ rel.T_ij))
    est, gt = path_length(np.array(T))[-1], path_length(seq.gt_se2)[-1]
    assert gt == pytest.approx(59.8, abs=0.5)
    assert abs(est / gt - 1) < 0.10, f"path {est:.2f} m vs ground truth {gt:.2f} m"
    assert np.sqrt(np.mean(np.array(step_err)[:, 0] ** 2)) < 0.2  # per-step forward RMS, m


def _body_pose(T_se2: np.ndarray, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """SE(3) body pose (4, 4): the SE(2) footprint, pitched and rolled about the body origin on the ground."""
    from bevfg.geometry import euler_zyx, se2_to_se3

    T = se2_to_se3(T_se2)
    T[:3, :3] = T[:3, :3] @ euler_zyx(np.radians(roll_deg), np.radians(pitch_deg), 0.0)
    return T


def test_ipm_level_recovers_motion_between_frames_pitched_differently(tex, camera):
    """Body pitch changing between the frames (vibration, braking) distorts one BEV against the other:
    ipm's shared pitch offset cannot absorb it; warping each frame at its own attitude can."""
    from bevfg.frontends.ipm import LevelledIpmFrontEnd

    T01 = se2(*MOTIONS["right"])
    att0, att1 = (np.radians(0.6), np.radians(0.2)), (np.radians(-0.4), np.radians(-0.3))
    im0 = synth.render(camera, _body_pose(np.eye(3), 0.6, 0.2), tex)
    im1 = synth.render(camera, _body_pose(T01, -0.4, -0.3), tex)
    level, plain = LevelledIpmFrontEnd(camera), IpmFrontEnd(camera)
    r = level.match(level.encode(im0, 0, 0.0, attitude=att0), level.encode(im1, 1, 0.1, attitude=att1))
    p = plain.match(plain.encode(im0, 0, 0.0), plain.encode(im1, 1, 0.1))
    err_level = se2_xyt(np.linalg.inv(T01) @ r.T_ij)
    err_plain = se2_xyt(np.linalg.inv(T01) @ p.T_ij)
    assert r.ok and np.all(np.abs(err_level[:2]) < 0.03) and abs(err_level[2]) < np.radians(0.2), err_level
    assert abs(err_plain[0]) > 0.1, err_plain  # 1 deg of pitch change: ~0.2 m on a 2.5 m step
    # at zero attitude it is ipm without the pitch refinement
    fixed = IpmFrontEnd(camera, refine_pitch=False)
    a = level.match(level.encode(im0, 0, 0.0, attitude=(0.0, 0.0)), level.encode(im1, 1, 0.1, attitude=(0.0, 0.0)))
    b = fixed.match(fixed.encode(im0, 0, 0.0), fixed.encode(im1, 1, 0.1))
    np.testing.assert_allclose(a.T_ij, b.T_ij, atol=1e-9)


def test_ipm_level_interface_and_errors(camera, pairs):
    from bevfg.errors import BevfgError
    from bevfg.frontends import make_frontend

    fe = make_frontend("ipm-level", camera)
    assert fe.name == "ipm-level" and fe.needs_attitude and fe.metric_scale and isinstance(fe, FrontEnd)
    assert not getattr(IpmFrontEnd(camera), "needs_attitude", False)
    im0 = pairs["left"][0]
    with pytest.raises(BevfgError, match="needs attitude"):
        fe.encode(im0, 0, 0.0)
    with pytest.raises(BevfgError, match="finite"):
        fe.encode(im0, 0, 0.0, attitude=(np.nan, 0.0))
    with pytest.raises(BevfgError, match="ipm-level"):
        IpmFrontEnd(camera).encode(im0, 0, 0.0, attitude=(0.0, 0.0))
    with pytest.raises(BevfgError, match="refine_pitch"):
        make_frontend("ipm-level", camera, refine_pitch=True)


def test_ipm_klt_seeded_by_a_prior_motion(camera, pairs):
    """A prior T_ij (another front end's step) seeds the tracker instead of the template search."""
    im0, im1, T01 = pairs["right"]
    fe = IpmFrontEnd(camera)
    c0, c1 = fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1)
    rough = T01 @ se2(0.3, -0.1, np.radians(1.0))  # 0.3 m and 1 deg off
    r = fe.match(c0, c1, prior=rough)
    assert r.ok and "seed_ncc" not in r.diagnostics  # the template search was not run
    err = se2_xyt(np.linalg.inv(T01) @ r.T_ij)
    assert np.all(np.abs(err[:2]) < 0.03) and abs(err[2]) < np.radians(0.2), err
    assert "seed_ncc" in fe.match(c0, c1).diagnostics


def test_ipm_fit_x_max_fits_only_the_matches_near_in_the_later_frame(camera, pairs):
    """fit_x_max drops the matches further ahead than it in frame j before the fit (the step stays
    right); with no fit of the near ones, all are fitted."""
    im0, im1, T01 = pairs["left"]
    full, near = IpmFrontEnd(camera), IpmFrontEnd(camera, fit_x_max=10.0)
    assert near.describe()["fit_x_max_m"] == 10.0 and full.describe()["fit_x_max_m"] is None
    a = full.match(full.encode(im0, 0, 0.0), full.encode(im1, 1, 0.1))
    b = near.match(near.encode(im0, 0, 0.0), near.encode(im1, 1, 0.1))
    uv_i, uv_j, _ = full.correspondences(full.encode(im0, 0, 0.0).data, full.encode(im1, 1, 0.1).data)
    want = int((full.grid.to_body(uv_j)[:, 0] < 10.0).sum())
    assert a.diagnostics["n_matches"] == len(uv_i) > b.diagnostics["n_matches"] == want > 0
    assert b.ok and b.diagnostics["fit_near"] == 1.0 and "fit_near" not in a.diagnostics
    err = se2_xyt(np.linalg.inv(T01) @ b.T_ij)
    assert np.all(np.abs(err[:2]) < 0.03) and abs(err[2]) < np.radians(0.3), err
    none_near = IpmFrontEnd(camera, fit_x_max=3.0).match(near.encode(im0, 0, 0.0), near.encode(im1, 1, 0.1))
    assert none_near.ok and none_near.diagnostics["fit_near"] == 0.0
    assert none_near.diagnostics["n_matches"] == len(uv_i)
    np.testing.assert_allclose(none_near.T_ij, a.T_ij, atol=1e-9)  # the fit of all matches


def test_ipm_match_fits_gives_the_near_fit_and_the_whole_fit_of_one_tracking(camera, pairs):
    im0, im1, _ = pairs["left"]
    near_fe, full = IpmFrontEnd(camera, fit_x_max=10.0), IpmFrontEnd(camera)
    codes = near_fe.encode(im0, 0, 0.0), near_fe.encode(im1, 1, 0.1)
    near, whole = near_fe.match_fits(*codes)
    np.testing.assert_allclose(near.T_ij, near_fe.match(*codes).T_ij, atol=1e-12)  # match's result
    np.testing.assert_allclose(whole.T_ij, full.match(*codes).T_ij, atol=1e-12)  # all matches
    assert near.diagnostics["n_matches"] < whole.diagnostics["n_matches"] and near.diagnostics["fit_near"] == 1.0
    a, b = full.match_fits(*codes)
    assert a is b  # no fit_x_max: one fit
    failed, whole3 = IpmFrontEnd(camera, fit_x_max=3.0).match_fits(*codes)  # no near fit: the whole one
    assert failed.diagnostics["fit_near"] == 0.0
    np.testing.assert_allclose(failed.T_ij, whole3.T_ij, atol=1e-12)
    _, uv_j, _ = full.correspondences(codes[0].data, codes[1].data)
    inside = int((np.abs(full.grid.to_body(uv_j)[:, 1]) < 2.0).sum())
    near2, corridor = near_fe.match_fits(*codes, whole_y_max=2.0)  # the whole fit within 2 m either side
    np.testing.assert_allclose(near2.T_ij, near.T_ij, atol=1e-12)  # the near fit unchanged
    assert corridor.diagnostics["n_matches"] == inside < whole.diagnostics["n_matches"]
    nowhere = IpmFrontEnd(camera, fit_x_max=3.0)
    fallback, _ = nowhere.match_fits(*codes, whole_y_max=2.0)  # no near fit: match's fit of all matches
    np.testing.assert_allclose(fallback.T_ij, nowhere.match(*codes).T_ij, atol=1e-12)
    assert (
        fallback.diagnostics["fit_near"] == 0.0 and fallback.diagnostics["n_matches"] == whole.diagnostics["n_matches"]
    )
    a, b = full.match_fits(*codes, whole_y_max=2.0)
    assert a.diagnostics["n_matches"] == whole.diagnostics["n_matches"] and b.diagnostics["n_matches"] == inside
