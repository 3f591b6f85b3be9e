"""The forward-motion study's evaluation: rows for variants and baselines, cached per checkpoint."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from bevfg.data import open_sequence


def study_configs() -> list[Path]:
    from experiments.forward_motion.study import CONFIG_DIR

    return sorted(CONFIG_DIR.glob("*.yaml"))


@pytest.mark.slow
def test_study_rows_are_cached_until_the_checkpoint_changes(tiny_sim_root, tmp_path, monkeypatch):
    import network.heldout
    from experiments.forward_motion import study
    from network.train import train
    from tests.network.test_train import _cfg

    final = train(_cfg(tiny_sim_root, tmp_path / "v", max_steps=2), progress=False)
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    rows = study.evaluate_study({"v": final}, [seq], [seq], stride=3, lengths=[10])
    names = [r["variant"] for r in rows]
    assert names[0] == "v" and "baseline: constant mean step" in names
    assert rows[0]["steps"] == 2 and rows[0]["step_trans_err_pct"] > 0
    assert (final.parent / "study_row.json").is_file()

    def boom(*a, **k):
        raise AssertionError("re-evaluated a cached variant")

    monkeypatch.setattr(network.heldout, "predict_steps", boom)
    again = study.evaluate_study({"v": final}, [seq], [seq], stride=3, lengths=[10])
    assert again[0] == rows[0]
    st = final.stat()
    os.utime(final, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a new checkpoint file: evaluated again
    with pytest.raises(AssertionError, match="re-evaluated"):
        study.evaluate_study({"v": final}, [seq], [seq], stride=3, lengths=[10])


@pytest.mark.slow
def test_a_true_attitude_row_of_a_checkpoint_is_its_own_row_and_cache(tiny_sim_root, tmp_path):
    from experiments.forward_motion import study
    from network.train import train
    from tests.network.test_train import _cfg

    final = train(_cfg(tiny_sim_root, tmp_path / "v", max_steps=2), progress=False)
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    finals = {"v": final, "v_true": final}
    rows = study.evaluate_study(finals, [seq], [seq], stride=3, lengths=[10], attitude={"v_true": "true"})
    assert [r["variant"] for r in rows[:2]] == ["v", "v_true"]
    assert rows[0]["step_trans_err_pct"] != rows[1]["step_trans_err_pct"]  # lifted differently
    assert (final.parent / "study_row.json").is_file() and (final.parent / "study_row_true.json").is_file()
    # rows lifted at the true attitude are keyed by its frame (the ground-levelled poses), the others not
    keys = [json.loads((final.parent / f).read_text())["key"] for f in ("study_row.json", "study_row_true.json")]
    assert "true_attitude" not in keys[0] and keys[1]["true_attitude"] == "ground"


@pytest.mark.slow
def test_a_cropped_row_of_a_checkpoint_encodes_the_crop(tiny_sim_root, tmp_path):
    from experiments.forward_motion import study
    from network.checkpoint import model_from_checkpoint
    from network.train import train
    from tests.network.test_train import _cfg

    final = train(_cfg(tiny_sim_root, tmp_path / "v", max_steps=2), progress=False)
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    crop = ("image_height=32", "crop_top=0.5")
    finals = {"v": final, "v_crop": final}
    rows = study.evaluate_study(finals, [seq], [seq], stride=3, lengths=[10], net_overrides={"v_crop": crop})
    assert [r["variant"] for r in rows[:2]] == ["v", "v_crop"]
    assert rows[0]["step_trans_err_pct"] != rows[1]["step_trans_err_pct"]
    assert (final.parent / "study_row_v_crop.json").is_file()
    model, _ = model_from_checkpoint(final, seq.camera, net_overrides=crop)
    assert model.cfg.crop_top == 0.5 and model.camera.height == 32
    with pytest.raises(ValueError, match="camera"):
        model_from_checkpoint(final, net_overrides=crop)


def test_test_time_variants_train_nothing_and_use_their_bases_checkpoint(tmp_path):
    from experiments.forward_motion.study import Variant, train_variants

    v = Variant("base_true", "", checkpoint_of="base", attitude="true")
    assert train_variants([v], tmp_path, budget_min=1, parallel=1) == {"base_true": tmp_path / "base" / "final.ckpt"}


def test_the_classical_reference_row_runs_ipm_level_at_the_gyro_attitude(tiny_sim_root, monkeypatch):
    from bevfg.frontends.ipm import LevelledIpmFrontEnd
    from experiments.forward_motion import study
    from network.dataset import imu_attitude

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    seen = []
    encode = LevelledIpmFrontEnd.encode
    monkeypatch.setattr(
        LevelledIpmFrontEnd, "encode", lambda self, *a, **kw: seen.append(kw["attitude"]) or encode(self, *a, **kw)
    )
    frames, steps = study.classical_steps(seq, 3)
    np.testing.assert_array_equal(frames, np.arange(0, len(seq), 3))
    assert steps.shape == (len(frames) - 1, 3, 3) and np.isfinite(steps).all()
    np.testing.assert_allclose(np.array(seen), imu_attitude(seq, frames))  # each frame at its gyro attitude
    rows = study.evaluate_study({}, [seq], [seq], stride=3, lengths=[10], classical=True)
    assert rows[-1]["variant"] == "reference: ipm-level, gyro attitude"
    assert np.isfinite(rows[-1]["step_trans_err_pct"])
    assert all(not r["variant"].startswith("reference") for r in study.evaluate_study({}, [seq], [seq], 3, [10]))


def test_refined_steps_take_the_trackers_forward_motion_within_the_gate(tiny_sim_root):
    from bevfg.eval.steps import gt_steps
    from bevfg.geometry import se2_xyt
    from experiments.forward_motion import study

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    frames = np.arange(0, len(seq), 3)
    truth = gt_steps(seq.gt_se2, frames)
    rough = truth.copy()
    rough[:, 0, 2] += 0.2  # a network 0.2 m long on every step
    none, info0 = study.refined_steps(seq, frames, rough, gate_m=1e-9)
    np.testing.assert_array_equal(none, rough)
    assert info0["refined_fraction"] == 0.0
    out, info = study.refined_steps(seq, frames, rough, gate_m=1.0)
    a, b = se2_xyt(out), se2_xyt(rough)
    np.testing.assert_allclose(a[:, 1:], b[:, 1:], atol=1e-12)  # lateral and yaw stay the network's
    changed = np.abs(a[:, 0] - b[:, 0]) > 1e-12
    assert changed.mean() == pytest.approx(info["refined_fraction"]) and changed.any()
    # where it refines, the tracker pulls the 0.2 m error in
    err = np.abs(a[changed, 0] - se2_xyt(truth)[changed, 0])
    assert np.median(err) < 0.1, err
    with pytest.raises(ValueError, match="gate_m"):
        study.refined_steps(seq, frames, rough, gate_m=0.0)


def test_refined_steps_blend_the_yaw_toward_the_trackers_whole_fit(tiny_sim_root):
    from bevfg.eval.steps import gt_steps
    from bevfg.geometry import se2, se2_xyt
    from experiments.forward_motion import study

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    frames = np.arange(0, len(seq), 3)
    truth = gt_steps(seq.gt_se2, frames)
    turned = truth @ se2(0.0, 0.0, np.radians(1.0))  # a network 1 degree off on every step
    out, info = study.refined_steps(seq, frames, turned, gate_m=1.0, yaw_weight=0.5, yaw_y_half_m=1.5)
    blended = np.abs(se2_xyt(out)[:, 2] - se2_xyt(turned)[:, 2]) > 1e-12
    assert blended.mean() == pytest.approx(info["yaw_blended_fraction"]) and blended.any()
    err = np.degrees(np.abs(se2_xyt(out)[blended, 2] - se2_xyt(truth)[blended, 2]))
    assert np.median(err) < 0.75, err  # half of the 1 degree taken out, give or take the tracker's error
    plain, info0 = study.refined_steps(seq, frames, turned, gate_m=1.0)
    assert info0["yaw_blended_fraction"] == 0.0
    np.testing.assert_allclose(se2_xyt(plain)[:, 2], se2_xyt(turned)[:, 2], atol=1e-12)


def test_the_default_row_refines_exactly_as_the_product_front_end(tiny_sim_root):
    """The study's bev-dwpvo-ground row (its settings, then the no-slip pass) is the product's refinement."""
    from bevfg.eval.steps import gt_steps
    from bevfg.frontends.ground_refined import GroundRefiner
    from bevfg.geometry import nonholonomic_step, se2
    from experiments.forward_motion import study
    from network.dataset import imu_attitude

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    frames = np.arange(0, len(seq), 3)
    net = gt_steps(seq.gt_se2, frames) @ se2(0.15, 0.02, np.radians(0.5))  # a network off in x, y and yaw
    g = study.BEV_DWPVO_GROUND
    out, _ = study.refined_steps(
        seq, frames, net, gate_m=g["refine_gate_m"], fit_x_max_m=g["refine_fit_x_max_m"],
        yaw_weight=g["refine_yaw_weight"], yaw_y_half_m=g["refine_yaw_y_half_m"],
    )  # fmt: skip
    study_steps = np.stack([nonholonomic_step(T) for T in out])
    refiner = GroundRefiner(seq.camera)  # the front end's defaults
    att = imu_attitude(seq, frames)
    codes = [
        refiner.encode(seq.image(int(k)), int(k), float(seq.stamps[k]), a) for k, a in zip(frames, att, strict=True)
    ]
    product = np.stack([refiner.refine(T, ci, cj).T_ij for T, ci, cj in zip(net, codes[:-1], codes[1:], strict=True)])
    np.testing.assert_array_equal(study_steps, product)
    assert not np.allclose(product, net)  # the refinement did something


def test_a_variants_test_time_processing_names_only_what_it_changes():
    from experiments.forward_motion.study import VARIANTS, Variant

    assert Variant("a", "").test_time() == {}
    assert Variant("a", "", refine_x_max_m=13.0).test_time() == {}  # the reach of no refinement
    assert Variant("a", "", refine_gate_m=0.8).test_time() == {"refine_gate_m": 0.8}
    got = Variant("a", "", refine_gate_m=0.8, refine_x_max_m=13.0, nonholonomic=True).test_time()
    assert got == {"refine_gate_m": 0.8, "refine_x_max_m": 13.0, "nonholonomic": True}
    assert Variant("a", "", nonholonomic=True).test_time() == {"nonholonomic": True}
    fit = Variant("a", "", refine_gate_m=0.8, refine_fit_x_max_m=10.0).test_time()
    assert fit == {"refine_gate_m": 0.8, "refine_fit_x_max_m": 10.0}
    band = Variant("a", "", refine_gate_m=0.8, refine_y_half_m=1.5, refine_yaw_weight=0.5).test_time()
    assert band == {"refine_gate_m": 0.8, "refine_y_half_m": 1.5, "refine_yaw_weight": 0.5}
    assert Variant("a", "", refine_y_half_m=1.5, refine_yaw_weight=0.5).test_time() == {}  # no refinement
    names = {v.name for v in VARIANTS}
    assert {"cpu_v3_crop_imu_nh", "cpu_v3_crop_imu_refined13_nh", "cpu_v3_crop_imu_refined_fit10_nh"} <= names


@pytest.mark.slow
def test_a_nonholonomic_row_and_a_tagged_evaluation_have_their_own_caches(tiny_sim_root, tmp_path, monkeypatch):
    import network.heldout
    from bevfg.geometry import nonholonomic_step
    from experiments.forward_motion import study
    from network.train import train
    from tests.network.test_train import _cfg

    final = train(_cfg(tiny_sim_root, tmp_path / "v", max_steps=2), progress=False)
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    seen = []
    real = network.heldout.predict_steps

    def spy(*a, **k):
        seen.append(real(*a, **k))
        return seen[-1]

    monkeypatch.setattr(network.heldout, "predict_steps", spy)
    finals = {"v": final, "v_nh": final}
    rows = study.evaluate_study(finals, [seq], [seq], 3, [10], post={"v_nh": {"nonholonomic": True}})
    frames, steps = seen[1]
    want = study.step_errors(study.gt_steps(seq.gt_se2, frames), nonholonomic_step(steps))
    assert rows[1]["variant"] == "v_nh" and rows[1]["step_trans_err_pct"] == pytest.approx(want.trans_err_pct)
    assert rows[0]["step_trans_err_pct"] != rows[1]["step_trans_err_pct"]
    key = json.loads((final.parent / "study_row_v_nh.json").read_text())["key"]
    assert key["nonholonomic"] is True
    study.evaluate_study({"v": final}, [seq], [seq], 3, [10], cache_tag="val")
    assert (final.parent / "study_row.val.json").is_file() and (final.parent / "study_row.json").is_file()


def test_the_ground_rows_run_the_bev_dwpvo_ground_front_ends_defaults():
    from bevfg.frontends.ground_refined import GroundRefineConfig
    from experiments.forward_motion.study import BEV_DWPVO_GROUND

    cfg = GroundRefineConfig()
    assert BEV_DWPVO_GROUND["refine_gate_m"] == cfg.gate_m
    assert BEV_DWPVO_GROUND["refine_fit_x_max_m"] == cfg.fit_x_max_m
    assert BEV_DWPVO_GROUND["nonholonomic"] == cfg.nonholonomic and cfg.rear_axle_m == 0.0
    assert BEV_DWPVO_GROUND["refine_yaw_y_half_m"] == cfg.yaw_y_half_m
    assert BEV_DWPVO_GROUND["refine_yaw_weight"] == cfg.yaw_weight


@pytest.mark.parametrize("path", sorted(study_configs()), ids=lambda p: p.stem)
def test_every_study_recipe_loads_strictly(path):
    from network.config import load_network_config
    from network.train_config import load_train_config

    cfg = load_train_config(path)
    load_network_config(cfg.network, cfg.network_overrides)


def test_every_trained_variant_names_a_recipe_that_loads_with_its_overrides():
    from bevfg.commands.train import resolve_train_config
    from experiments.forward_motion.study import VARIANTS, recipe
    from network.config import load_network_config
    from network.train_config import load_train_config

    trained = [v for v in VARIANTS if not v.checkpoint_of]
    assert trained and all(v.config for v in trained)
    for v in trained:
        cfg = load_train_config(resolve_train_config(recipe(v.config)), v.overrides)
        load_network_config(cfg.network, cfg.network_overrides)
    # the stages of the shipped models run the product's recipes, the levers the study's own
    assert recipe("bevdwpvo-cpu_stage2") == "bevdwpvo-cpu_stage2"
    assert recipe("crop_mirror").endswith("experiments/forward_motion/configs/train/crop_mirror.yaml")


def test_the_shipped_models_are_linked_as_their_variants(tmp_path):
    from experiments.forward_motion.study import SHIPPED, VARIANTS, link_shipped, variant_checkpoint

    repo = Path(__file__).resolve().parents[2]
    out = link_shipped(tmp_path / "shipped", repo)
    names = {v.name for v in VARIANTS}
    assert set(SHIPPED) <= names
    for name, model in SHIPPED.items():
        link = out / name / "final.ckpt"
        assert link.is_symlink() and link.resolve() == (repo / model).resolve()
    link_shipped(out, repo)  # again: the links stay
    on_shipped = [v.name for v in VARIANTS if variant_checkpoint(v, out).exists()]
    assert {"cpu_v3_ft", "cpu_v3_crop_imu_ground", "bev_regress"} <= set(on_shipped)
