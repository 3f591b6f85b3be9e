"""ipm and ipm-level on rendered pairs: motion, bad input, the fit API, KITTI (also test_ground, test_procrustes)."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from bevfg.frontends import FrameCode, FrontEnd
from bevfg.frontends.ipm import IpmFrontEnd
from bevfg.geometry import path_length, se2, se2_relative, se2_xyt
from bevfg.types import MatchFailure
from tests.bevfg.frontends import synth
from tests.bevfg.frontends.conftest import MOTIONS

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
        assert rel.failure in (MatchFailure.TOO_FEW_MATCHES, MatchFailure.TOO_FEW_INLIERS)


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
    assert not IpmFrontEnd(camera).needs_attitude and not fe.takes_prior and fe.max_baseline_m is None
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
    corr = full.correspondences(full.encode(im0, 0, 0.0), full.encode(im1, 1, 0.1))
    want = int((full.grid.to_body(corr.uv_j)[:, 0] < 10.0).sum())
    assert a.diagnostics["n_matches"] == len(corr.uv_i) > b.diagnostics["n_matches"] == want > 0
    assert b.ok and b.diagnostics["fit_near"] == 1.0 and "fit_near" not in a.diagnostics
    err = se2_xyt(np.linalg.inv(T01) @ b.T_ij)
    assert np.all(np.abs(err[:2]) < 0.03) and abs(err[2]) < np.radians(0.3), err
    none_near = IpmFrontEnd(camera, fit_x_max=3.0).match(near.encode(im0, 0, 0.0), near.encode(im1, 1, 0.1))
    assert none_near.ok and none_near.diagnostics["fit_near"] == 0.0
    assert none_near.diagnostics["n_matches"] == len(corr.uv_i)
    np.testing.assert_allclose(none_near.T_ij, a.T_ij, atol=1e-9)  # the fit of all matches


def test_ipm_fit_and_fit_corridor_of_one_tracking(camera, pairs):
    """``fit`` is match's fit of a pair's correspondences; ``fit_corridor`` fits all of them, or those
    within a lateral band, whatever fit_x_max."""
    im0, im1, _ = pairs["left"]
    near_fe, full = IpmFrontEnd(camera, fit_x_max=10.0), IpmFrontEnd(camera)
    codes = near_fe.encode(im0, 0, 0.0), near_fe.encode(im1, 1, 0.1)
    corr = near_fe.correspondences(*codes)
    near, whole = near_fe.fit(*codes, corr), near_fe.fit_corridor(*codes, corr)
    np.testing.assert_allclose(near.T_ij, near_fe.match(*codes).T_ij, atol=1e-12)  # match's result
    np.testing.assert_allclose(whole.T_ij, full.match(*codes).T_ij, atol=1e-12)  # all matches
    assert near.diagnostics["n_matches"] < whole.diagnostics["n_matches"] and near.diagnostics["fit_near"] == 1.0
    assert "fit_near" not in whole.diagnostics
    nowhere = IpmFrontEnd(camera, fit_x_max=3.0)
    failed = nowhere.fit(*codes, corr)  # no near fit: the fit of all matches
    assert failed.diagnostics["fit_near"] == 0.0
    assert failed.diagnostics["n_matches"] == whole.diagnostics["n_matches"]
    np.testing.assert_allclose(failed.T_ij, whole.T_ij, atol=1e-12)
    np.testing.assert_allclose(nowhere.fit_corridor(*codes, corr).T_ij, whole.T_ij, atol=1e-12)
    inside = int((np.abs(full.grid.to_body(corr.uv_j)[:, 1]) < 2.0).sum())
    corridor = near_fe.fit_corridor(*codes, corr, y_half_m=2.0)  # the whole fit within 2 m either side
    assert corridor.diagnostics["n_matches"] == inside < whole.diagnostics["n_matches"]
    assert full.fit_corridor(*codes, corr, y_half_m=2.0).diagnostics["n_matches"] == inside


def test_ipm_failure_reasons(camera, pairs):
    """Too few correspondences, and too few of them consistent, say so (an Enum, no float codes)."""
    from bevfg.frontends.ipm import Correspondences

    im0, im1, _ = pairs["left"]
    fe = IpmFrontEnd(camera)
    codes = fe.encode(im0, 0, 0.0), fe.encode(im1, 1, 0.1)
    corr = fe.correspondences(*codes)
    few = fe.fit(*codes, Correspondences(corr.uv_i[:5], corr.uv_j[:5], {}))
    assert not few.ok and few.failure is MatchFailure.TOO_FEW_MATCHES and few.diagnostics["n_matches"] == 5
    rng = np.random.default_rng(0)
    n = 20  # enough to try a fit, too few for 12 to agree by chance
    scrambled = Correspondences(corr.uv_i[:n], corr.uv_i[:n] + rng.uniform(-40, 40, (n, 2)), {})
    bad = fe.fit(*codes, scrambled)
    assert not bad.ok and bad.failure is MatchFailure.TOO_FEW_INLIERS
    assert np.all(np.diag(bad.cov) >= 1e2) and np.array_equal(bad.T_ij, np.eye(3))
