"""``--frontend auto``: the learned model's domain check, its probe and running monitor, and the
guards on its skip edges and on ``max_baseline_m``."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevfg.data import open_sequence
from bevfg.errors import InputFileError
from bevfg.frontends import FRONTENDS, FrameCode, FrontEnd
from bevfg.frontends.ipm import IpmFrontEnd
from bevfg.geometry import se2, se2_relative
from bevfg.pipeline.autoselect import geometric_frontend, make_monitor
from bevfg.pipeline.domain import ModelDomain, check_domain, image_is_grey, model_domain
from bevfg.pipeline.guard import ForwardCheck, ForwardMonitor, forward, skip_edge_verdict
from bevfg.pipeline.odometry import Odometry
from bevfg.pipeline.run import DEFAULT_MODEL, LEVELLED_MODEL, RunOptions, run_sequence
from bevfg.types import Camera, RelativePose
from graph.config import load_graph_config

SIGMA = np.array([0.02, 0.02, 0.002])


def _scaled(T: np.ndarray, s: float) -> np.ndarray:
    T = np.array(T, dtype=np.float64)
    T[:2, 2] *= s
    return T


class TruthFrontEnd(FrontEnd):
    """Ground-truth edges, translations scaled by ``scale(i, j)``: a learned front end with a known bias."""

    name = "truth"
    description = "ground truth, translations scaled"
    takes_model = True

    def __init__(self, seq, scale=lambda i, j: 1.0, name="truth"):
        self.gt, self.scale, self.name = seq.gt_se2, scale, name

    def encode(self, image, k, t, attitude=None):
        return FrameCode(k, t, None)

    def match(self, ci, cj, prior=None):
        T = _scaled(se2_relative(self.gt[ci.k], self.gt[cj.k]), self.scale(ci.k, cj.k))
        return RelativePose(ci.k, cj.k, T, np.diag(SIGMA**2), 1.0, True, {})


@pytest.fixture()
def tiny(tiny_sim_root):
    return open_sequence(tiny_sim_root / "sequences" / "00")


# ---------------------------------------------------------------------------------------- domain


def _names(checks, ok):
    return {c.name for c in checks if c.ok is ok}


def test_the_shipped_models_cover_a_simulator_world_and_not_the_kitti_camera(tiny, kitti06_snippet):
    kitti = open_sequence(kitti06_snippet)
    for model in (DEFAULT_MODEL, LEVELLED_MODEL):
        dom = model_domain(model)
        assert dom.scene == "sim" and dom.colour is True and dom.camera is not None
        sim = check_domain(dom, tiny.camera, tiny.kind, image_is_grey(tiny.image(0)))
        assert all(c.ok for c in sim), [c for c in sim if not c.ok]
        real = check_domain(dom, kitti.camera, kitti.kind, image_is_grey(kitti.image(0)))
        # KITTI's level grey camera on a real road: the field of view and height match the simulator's.
        assert _names(real, False) == {"scene", "image colour", "camera pitch"}
        assert {"horizontal field of view", "vertical field of view", "camera height"} <= _names(real, True)


def test_the_domain_check_by_hand():
    K = np.array([[100.0, 0, 99.5], [0, 100.0, 49.5], [0, 0, 1]])  # 200x100: ±45°, ±26.6°
    level = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1.0]])
    dom = ModelDomain(Camera(K, level, 200, 100), 0.0, "real", ("x",), None)
    assert all(c.ok for c in check_domain(dom, Camera(K, level, 200, 100), "kitti", grey=True))
    half = Camera(K * [[2], [2], [1]], level, 200, 100)  # twice the focal length: ±26.6°, well outside 10 %
    assert _names(check_domain(dom, half, "kitti", True), False) == {
        "horizontal field of view",
        "vertical field of view",
    }
    high = level.copy()
    high[2, 3] = 1.8  # 20 % higher
    assert _names(check_domain(dom, Camera(K, high, 200, 100), "kitti", False), False) == {"camera height"}
    assert _names(check_domain(dom, Camera(K, level, 200, 100), "sim", False), False) == {"scene"}
    unknown = ModelDomain(None, 0.0, "unknown", (), None)
    assert _names(check_domain(unknown, Camera(K, level, 200, 100), "sim", False), False) == {"camera", "scene"}


def test_a_checkpoint_records_the_same_domain_as_its_model_card():
    card, ckpt = model_domain(DEFAULT_MODEL), model_domain(DEFAULT_MODEL / "model.pt")
    assert (ckpt.scene, ckpt.sources, ckpt.crop_top) == (card.scene, card.sources, card.crop_top)
    np.testing.assert_allclose(ckpt.camera.K, card.camera.K)


def test_a_model_directory_without_a_card_has_an_unknown_domain(tmp_path):
    dom = model_domain(tmp_path)
    assert dom.camera is None and dom.scene == "unknown"
    (tmp_path / "model_card.json").write_text("{not json")
    with pytest.raises(InputFileError, match=r"model_card\.json"):
        model_domain(tmp_path)


def test_the_geometric_fallback_is_the_first_registered(monkeypatch):
    monkeypatch.delitem(FRONTENDS, "mono-ground", raising=False)
    assert geometric_frontend() == "ipm"
    monkeypatch.setitem(FRONTENDS, "mono-ground", ("bevfg.frontends.ipm", "IpmFrontEnd"))
    assert geometric_frontend() == "mono-ground"


# ----------------------------------------------------------------------------------- the monitor


def test_the_forward_monitor_by_hand():
    wheel = ForwardMonitor(ForwardCheck(min_edges=3), "wheel")
    for _ in range(2):
        wheel.add((0.2, 0.01**2), (1.0, 0.01**2))
    assert wheel.verdict() is None  # fewer than min_edges
    wheel.add((0.2, 0.01**2), (1.0, 0.01**2))
    assert wheel.ratio() == pytest.approx(0.2)
    assert "0.20x the wheel's over 3" in wheel.verdict()
    vague = ForwardMonitor(ForwardCheck(min_edges=3), "wheel")
    for _ in range(3):
        vague.add((0.2, 1.0), (1.0, 1.0))  # chi-square 3 * 0.64 / 2 = 0.96: no evidence
    assert vague.verdict() is None
    more = make_monitor("wheel")
    geo = make_monitor("ipm")  # one-sided: more motion than a geometric front end is no evidence
    for _ in range(10):
        more.add((1.6, 0.01**2), (1.0, 0.01**2))
        geo.add((1.6, 0.01**2), (1.0, 0.01**2))
    assert more.verdict() is not None and geo.verdict() is None
    once = make_monitor("wheel")
    once.add((1.0, 0.01), (1.0, 0.01), (0, 3))
    once.add((9.0, 0.01), (1.0, 0.01), (0, 3))  # the probe's edge met again by the run: not counted
    assert once.tested == 1 and len(once.pairs) == 1


def test_skip_edge_verdict_by_hand():
    assert skip_edge_verdict((0.6, 0.01), (3.0, 0.02)).rejected  # 0.2x its chain
    assert skip_edge_verdict((7.0, 0.01), (3.0, 0.02)).rejected  # 2.3x
    kept = skip_edge_verdict((2.8, 0.01), (3.0, 0.0))  # 2 sigma
    assert kept.scale == 1.0 and kept.z == pytest.approx(2.0)
    inflated = skip_edge_verdict((2.5, 0.01), (3.0, 0.0))  # 5 sigma: inflate to 3 sigma
    assert inflated.scale == pytest.approx(0.25 / 9 / 0.01)
    assert forward(np.array([[1, 0, 3.0], [0, 1, 4.0], [0, 0, 1]]), np.diag([1.0, 4.0, 1.0]))[1] == pytest.approx(
        (9 * 1 + 16 * 4) / 25
    )


def test_skip_edge_heading_verdict_by_hand():
    # Heading changes of 0.100 and 0.102 rad with variances 1e-6 + 0 (sigma 1 mrad): 2 sigma, kept.
    kept = skip_edge_verdict((3.0, 0.01), (3.0, 0.01), yaw=((0.102, 1e-6), (0.100, 0.0)))
    assert kept.scale == 1.0 and kept.z == pytest.approx(2.0) and kept.yaw_diff == pytest.approx(0.002)
    # 5 mrad apart: 5 sigma, the covariance scaled to put it at 3 sigma: 0.005² / 9 / 1e-6.
    inflated = skip_edge_verdict((3.0, 0.01), (3.0, 0.01), yaw=((0.105, 1e-6), (0.100, 0.0)))
    assert inflated.scale == pytest.approx(0.005**2 / 9 / 1e-6)
    # The larger of the forward and heading factors.
    both = skip_edge_verdict((2.5, 0.01), (3.0, 0.0), yaw=((0.105, 1e-6), (0.100, 0.0)))
    assert both.scale == pytest.approx(max(0.25 / 9 / 0.01, 0.005**2 / 9 / 1e-6))
    # 6 degrees off its chain, however wide its sigma: rejected; across the ±pi cut, 2 degrees apart: kept.
    assert skip_edge_verdict((3.0, 0.01), (3.0, 0.01), yaw=((np.radians(16), 1.0), (np.radians(10), 1.0))).rejected
    wrap = skip_edge_verdict((3.0, 0.01), (3.0, 0.01), yaw=((np.radians(179), 1.0), (np.radians(-179), 1.0)))
    assert not wrap.rejected and wrap.yaw_diff == pytest.approx(np.radians(-2))


class TurnedFrontEnd(TruthFrontEnd):
    """A training-free front end (no model) whose skip edges' heading is off by ``dyaw`` rad."""

    takes_model = False

    def __init__(self, seq, dyaw):
        super().__init__(seq)
        self.dyaw = dyaw

    def match(self, ci, cj, prior=None):
        rel = super().match(ci, cj)
        if cj.k - ci.k == 1:
            return rel
        return replace(rel, T_ij=rel.T_ij @ se2(0.0, 0.0, self.dyaw))


def test_a_geometric_skip_edge_turned_off_its_chain_is_rejected_or_inflated(tiny):
    cfg = load_graph_config("default")
    for dyaw, guard in ((np.radians(10.0), 2), (0.03, 1)):  # 10 degrees: rejected; 7-9 sigma: inflated
        odo = Odometry(TurnedFrontEnd(tiny, dyaw), cfg)
        for k in range(len(tiny)):
            odo.step(tiny.image(k), tiny.stamps[k], k)
        skips = [e for e in odo.log.edges if e.j - e.i > 1]
        assert skips and all(e.diagnostics["guard"] == guard for e in skips), dyaw
        assert all(e.diagnostics["chain_dyaw"] == pytest.approx(dyaw, abs=1e-9) for e in skips)
    assert odo.log.skip_inflated == len(skips) and all(e.cov[2, 2] > SIGMA[2] ** 2 for e in skips)


def test_a_skip_edge_a_fifth_of_its_chain_is_rejected_and_a_biased_one_inflated(tiny):
    cfg = load_graph_config("default")
    short = Odometry(TruthFrontEnd(tiny, lambda i, j: 1.0 if j - i == 1 else 0.2), cfg)
    biased = Odometry(TruthFrontEnd(tiny, lambda i, j: 1.0 if j - i == 1 else 0.9), cfg)
    for k in range(len(tiny)):
        short.step(tiny.image(k), tiny.stamps[k], k)
        biased.step(tiny.image(k), tiny.stamps[k], k)
    skips = [e for e in short.log.edges if e.j - e.i > 1]
    moving = [e for e in skips if np.hypot(*se2_relative(tiny.gt_se2[e.i], tiny.gt_se2[e.j])[:2, 2]) > 0.2]
    assert moving and short.log.skip_rejected == len(moving)
    assert all(e.diagnostics["guard"] == 2 for e in moving)
    # Rejected edges never reach the graph: the smoothed path keeps the chain's length, which
    # trusting them would shrink (the same edges with the guard off).
    trusting = Odometry(TruthFrontEnd(tiny, lambda i, j: 1.0 if j - i == 1 else 0.2), cfg)
    trusting._guard_skips = False
    for k in range(len(tiny)):
        trusting.step(tiny.image(k), tiny.stamps[k], k)
    truth = np.hypot(*se2_relative(tiny.gt_se2[0], tiny.gt_se2[-1])[:2, 2])
    guarded = np.hypot(*short.trajectories()["smoothed"].poses[-1][:2, 2])
    trusted = np.hypot(*trusting.trajectories()["smoothed"].poses[-1][:2, 2])
    assert abs(guarded / truth - 1) < 0.03 < abs(trusted / truth - 1)
    assert biased.log.skip_rejected == 0 and biased.log.skip_inflated > 0
    inflated = [e for e in biased.log.edges if e.diagnostics.get("guard") == 1]
    assert all(e.cov[0, 0] > SIGMA[0] ** 2 for e in inflated)


def test_max_baseline_is_checked_against_the_wheel_not_the_models_own_shrunken_motion(tiny):
    gt = tiny.gt_se2
    step = np.hypot(*np.diff(gt[:, :2, 2], axis=0).T)
    limit = float(np.median(step) * 1.5)
    counts = {}
    for wheel in (None, tiny.wheel):
        fe = TruthFrontEnd(tiny, lambda i, j: 0.2)  # every edge a fifth of the truth
        fe.max_baseline_m = limit
        odo = Odometry(fe, load_graph_config("default"), wheel=wheel)
        for k in range(len(tiny)):
            odo.step(tiny.image(k), tiny.stamps[k], k)
        counts[wheel is not None] = odo.log.beyond_baseline
    K = load_graph_config("default").max_visual_edges
    far = sum(
        np.hypot(*se2_relative(gt[i], gt[j])[:2, 2]) > limit * 1.1
        for j in range(len(gt))
        for i in range(max(0, j - K), j - 1)
    )
    assert counts[False] == 0  # by its own (shrunken) motion no edge is long
    assert counts[True] >= far > 0


def test_the_running_monitor_switches_to_the_fallback_when_the_learned_steps_collapse(tiny):
    collapse = 16
    learned = TruthFrontEnd(tiny, lambda i, j: 1.0 if j < collapse else 0.2, name="learned")
    fallback = TruthFrontEnd(tiny, name="geometric")
    fallback.takes_model = False
    cfg = load_graph_config("default", ("sensors.wheel=true",))
    odo = Odometry(learned, cfg, wheel=tiny.wheel, monitor=make_monitor("wheel"), fallback=fallback)
    for k in range(len(tiny)):
        odo.step(tiny.image(k), tiny.stamps[k], k)
    sw = odo.log.switched
    assert sw is not None and sw["to"] == "geometric" and collapse < sw["frame"] < collapse + 12
    assert "the learned forward motion is" in sw["reason"] and "wheel" in sw["reason"]
    assert odo.frontend is fallback
    # From the switch on every edge is the fallback's (the truth): the raw chain's later steps are exact.
    raw, gt = odo.trajectories()["raw"].poses, tiny.gt_se2
    for k in range(sw["frame"], len(tiny)):
        np.testing.assert_allclose(se2_relative(raw[k - 1], raw[k]), se2_relative(gt[k - 1], gt[k]), atol=1e-6)


# -------------------------------------------------------------------------- a real clip, end to end


class ShrunkIpm(IpmFrontEnd):
    """A stand-in learned model (``takes_model``) whose steps are 0.2x the IPM front end's."""

    name = "bev-dwpvo"
    takes_model = True
    recommended_stride = 3
    max_baseline_m = 6.0

    def __init__(self, camera, model, backend="onnx"):
        super().__init__(camera)

    def match(self, code_i, code_j, prior=None):
        rel = super().match(code_i, code_j)
        cov = None if rel.cov is None else rel.cov * np.diag([0.2, 0.2, 1.0]) ** 2
        return RelativePose(rel.i, rel.j, _scaled(rel.T_ij, 0.2), cov, rel.score, rel.ok, rel.diagnostics, rel.failure)


def _card_for(camera: Camera, path: Path) -> Path:
    """A model directory whose card says it was trained on real footage from exactly this camera."""
    path.mkdir()
    cam = {"K": np.asarray(camera.K).tolist(), "T_body_cam": np.asarray(camera.T_body_cam).tolist()}
    card = {"camera": {**cam, "width": camera.width, "height": camera.height}}
    card["training"] = {"config": {"data": {"train": ["recordings/road/00"]}}}
    (path / "model_card.json").write_text(json.dumps(card))
    return path


@pytest.mark.slow
def test_a_learned_model_shrinking_a_real_clip_is_replaced_by_the_geometric_estimate(
    kitti06_snippet, tmp_path, monkeypatch
):
    monkeypatch.setitem(FRONTENDS, "bev-dwpvo", (__name__, "ShrunkIpm"))
    monkeypatch.delitem(FRONTENDS, "mono-ground", raising=False)
    seq = open_sequence(kitti06_snippet)
    model = _card_for(seq.camera, tmp_path / "model")
    out = tmp_path / "run"
    opts = RunOptions(model=str(model), stride=3, end=22, plots=False)
    res = run_sequence(kitti06_snippet, out, opts, progress=False)
    assert res.frontend == "ipm"
    assert (
        "in its training domain, but on the first frames the learned forward motion is 0.20x the ipm's"
        in res.frontend_reason
    )
    report = (out / "report.md").read_text()
    assert "- front end used: ipm (bev-dwpvo is in its training domain, but on the first frames" in report
    info = json.loads((out / "metrics.json").read_text())
    assert info["run"]["frontend"]["name"] == "ipm" and info["run"]["frames"] == 8
    # The geometric estimate's path, not a fifth of it.
    gt = info["metrics"]["raw"]["row"]
    assert gt["rte_pct"] < 20


def test_the_shipped_model_on_the_kitti_camera_is_out_of_its_domain(kitti06_snippet, tmp_path, monkeypatch):
    """The domain check decides before any frame is encoded: no network is built."""
    monkeypatch.delitem(FRONTENDS, "mono-ground", raising=False)
    clip = tmp_path / "clip"
    clip.mkdir()
    shutil.copy(kitti06_snippet / "calib.txt", clip)
    shutil.copy(kitti06_snippet / "poses.txt", clip)
    (clip / "poses.txt").write_text("".join((kitti06_snippet / "poses.txt").read_text().splitlines(True)[:4]))
    (clip / "image_0").mkdir()
    for k in range(4):
        shutil.copy(kitti06_snippet / "image_0" / f"{k:06d}.png", clip / "image_0")
    res = run_sequence(clip, tmp_path / "run", RunOptions(plots=False), progress=False)
    assert res.frontend == "ipm"
    assert res.frontend_reason.startswith(f"bev-dwpvo ({DEFAULT_MODEL}) is out of its training domain: ")
    for why in ("camera pitch", "scene real sequence vs trained on sim", "image colour grey images"):
        assert why in res.frontend_reason


def test_chi2_quantile_against_scipy():
    from scipy.stats import chi2

    from bevfg.pipeline.guard import chi2_quantile

    for k in (6, 8, 12, 30, 100, 400):
        assert chi2_quantile(0.999, k) == pytest.approx(chi2.ppf(0.999, k), rel=0.012)
        for p in (0.5, 0.9, 0.95, 0.99):
            assert chi2_quantile(p, k) == pytest.approx(chi2.ppf(p, k), rel=0.003)
    with pytest.raises(ValueError):
        chi2_quantile(1.0, 5)


def test_a_model_trained_on_grey_renders_is_in_its_domain_on_grey_images(tmp_path):
    # The training worlds' meta.yaml says grey: the colour check then wants grey images; mixed worlds
    # leave it unchecked; worlds that are not here keep the simulator's default, colour.
    K = np.array([[100.0, 0, 99.5], [0, 100.0, 49.5], [0, 0, 1]])
    level = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1.0]])
    cam = {"K": K.tolist(), "T_body_cam": level.tolist(), "width": 200, "height": 100}
    for name, grey in (("40", True), ("41", True), ("50", False)):
        (tmp_path / "sim" / "sequences" / name).mkdir(parents=True)
        (tmp_path / "sim" / "sequences" / name / "meta.yaml").write_text(f"seed: 1\ngrey: {str(grey).lower()}\n")

    def domain(train):
        model = tmp_path / f"model{len(list(tmp_path.glob('model*')))}"
        model.mkdir()
        card = {"camera": cam, "training": {"config": {"data": {"train": train}}}}
        (model / "model_card.json").write_text(json.dumps(card))
        return model_domain(model)

    grey = domain([str(tmp_path / "sim" / "sequences" / "4?")])
    assert grey.scene == "sim" and grey.colour is False
    checks = {c.name: c for c in check_domain(grey, Camera(K, level, 200, 100), "sim", grey=True)}
    assert checks["image colour"].ok
    checks = {c.name: c for c in check_domain(grey, Camera(K, level, 200, 100), "sim", grey=False)}
    assert not checks["image colour"].ok and "trained on grey" in checks["image colour"].detail
    assert domain([str(tmp_path / "sim" / "sequences")]).colour is None  # grey and colour worlds
    assert domain(["data/sim/sequences/does_not_exist"]).colour is True
