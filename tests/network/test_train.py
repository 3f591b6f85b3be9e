"""Training: the loss falls on a tiny simulated sequence; an interrupted run resumes exactly."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bevfg.config import from_dict
from network.checkpoint import load_checkpoint, model_from_checkpoint
from network.train import train
from network.train_config import TrainConfig
from tests.conftest import TINY_NET


def _cfg(root, out, **optim) -> TrainConfig:
    seq = str(root / "sequences" / "00")
    return from_dict(
        TrainConfig,
        {
            "network": "cpu",
            "network_overrides": TINY_NET,
            "data": {
                "train": [seq],
                "val": [seq],
                "pairs": {"min_m": 0.5, "max_m": 4.0, "max_gap": 10, "rot_prob": 0.3},
                "pairs_per_epoch": optim.pop("pairs_per_epoch", 8),
                "val_pairs": 8,
                "augment": True,
            },
            "optim": {"batch_size": 4, "lr": 3e-3, "gkp_steps": 0, "gct_steps": 0, **optim},
            "seed": 7,
            "out": str(out),
            "checkpoint_every": 2,
            "val_every": 0,
            "log_every": 1,
            "threads": 1,
        },
    )


def _column(out, name):
    with open(out / "log.csv") as f:
        return np.array([float(r[name]) for r in csv.DictReader(f)])


def _losses(out):
    return _column(out, "loss")


@pytest.mark.slow
def test_loss_falls_on_tiny_sequence(tiny_sim_root, tmp_path):
    cfg = _cfg(tiny_sim_root, tmp_path / "run", max_steps=40)
    final = train(cfg, progress=False)
    loss = _losses(tmp_path / "run")
    assert len(loss) == 40
    start, end = loss[:4].mean(), loss[-6:].mean()
    assert end < 0.5 * start, f"loss did not fall well below its start: {start:.3f} -> {end:.3f}"
    ckpt = load_checkpoint(final)
    assert ckpt["state"]["step"] == 40
    assert {"val_trans_err_pct", "val_yaw_err_deg"} <= set(ckpt["metrics"])
    model, _ = model_from_checkpoint(final)
    assert not model.training
    assert (tmp_path / "run" / "config.yaml").is_file() and (tmp_path / "run" / "val.csv").is_file()


@pytest.mark.slow
def test_interrupted_then_resumed_equals_uninterrupted(tiny_sim_root, tmp_path):
    # 12 pairs per epoch, batch 4: 3 steps per epoch, so the run crosses epoch boundaries
    # (lr decay) and stops mid-epoch at step 4.
    full = train(_cfg(tiny_sim_root, tmp_path / "full", max_steps=7, pairs_per_epoch=12), progress=False)
    train(_cfg(tiny_sim_root, tmp_path / "cut", max_steps=4, pairs_per_epoch=12), progress=False)
    assert load_checkpoint(tmp_path / "cut" / "last.ckpt")["state"]["step"] == 4
    resumed = train(_cfg(tiny_sim_root, tmp_path / "cut", max_steps=7, pairs_per_epoch=12), progress=False)
    a, b = load_checkpoint(full), load_checkpoint(resumed)
    timing = ("train_seconds",)
    assert {k: v for k, v in a["state"].items() if k not in timing} == {
        k: v for k, v in b["state"].items() if k not in timing
    }
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), f"parameter {k} differs after resume"
    np.testing.assert_array_equal(_losses(tmp_path / "full"), _losses(tmp_path / "cut"))
    assert a["scheduler"] == b["scheduler"]


def test_match_loss_zero_at_true_matches_and_grows_with_error():
    from bevfg.geometry import se2, transform_points
    from network.config import load_network_config
    from network.losses import match_loss

    cfg = load_network_config("cpu")
    T_ij = se2(1.5, 0.2, 0.1)
    kp_i = np.stack(np.meshgrid(np.linspace(4, 20, 5), np.linspace(-8, 8, 5)), -1).reshape(-1, 2)
    kp_j = transform_points(np.linalg.inv(T_ij), kp_i)  # q = T_ji p

    class Est:
        kpts_i = torch.tensor(kp_i)[None]
        kpts_j = torch.tensor(kp_j)[None]

    T = torch.tensor(T_ij)[None].float()
    assert float(match_loss(Est, T, cfg)) < 1e-6
    Est.kpts_j = Est.kpts_j + torch.tensor([2.0, 0.0])
    assert float(match_loss(Est, T, cfg)) == pytest.approx(2.0 - 0.5 * cfg.cell, rel=1e-4)


def test_match_ce_small_at_confident_true_matches_large_elsewhere():
    from bevfg.geometry import se2, transform_points
    from network.config import load_network_config
    from network.keypoints import cell_centres, grid_of
    from network.losses import match_ce

    cfg = load_network_config("cpu")

    class Model:
        pass

    model = Model()
    model.cfg, model.grid = cfg, grid_of(cfg)
    centres = cell_centres(model.grid).reshape(-1, 2).double()  # (HW, 2)
    T_ij = se2(2.0, 0.0, 0.0)  # 2 m forward: 5 whole cells
    kp_i = centres[torch.tensor([1000, 1500, 2000])].numpy()
    q = transform_points(np.linalg.inv(T_ij), kp_i)

    def est_with(targets):
        d = torch.cdist(torch.tensor(targets), centres)
        prob = torch.zeros(1, 3, centres.shape[0])
        prob[0, torch.arange(3), d.argmin(1)] = 1.0

        class E:
            kpts_i = torch.tensor(kp_i)[None]

        E.prob = prob
        return E

    T = torch.tensor(T_ij)[None].float()
    assert float(match_ce(est_with(q), T, model)) < 1e-3
    assert float(match_ce(est_with(kp_i), T, model)) > 10  # everything matched at zero motion


def test_ukvw_checkpoint_matches_without_validity(tmp_path):
    """A model trained with use_valid=false is evaluated, exported and run without validity weights."""
    from bevfg.config import to_dict
    from network.checkpoint import CHECKPOINT_FORMAT, camera_to_dict
    from network.config import load_camera, load_network_config
    from network.export import export_onnx
    from network.model import BEVOdometryNet
    from network.onnx_runner import OnnxOdometry

    cfg = load_network_config("cpu", TINY_NET)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, load_camera("sim", cfg)).eval()
    state = {"network_config": to_dict(cfg), "camera": camera_to_dict(net.camera), "model": net.state_dict()}
    for use_valid in (True, False):
        path = tmp_path / f"{use_valid}.ckpt"
        torch.save({"format": CHECKPOINT_FORMAT, **state, "train_config": {"use_valid": use_valid}}, path)
        model, _ = model_from_checkpoint(path)
        assert model.use_valid is use_valid
        x = torch.rand(2, 3, cfg.image_height, cfg.image_width)
        with torch.no_grad():
            mi, mj = model.encode(x[:1]), model.encode(x[1:])
            default, explicit = model.match(mi, mj), model.match(mi, mj, use_valid=use_valid)
            other = model.match(mi, mj, use_valid=not use_valid)
        torch.testing.assert_close(default.weights, explicit.weights)
        assert not torch.allclose(default.weights, other.weights)
        runner = OnnxOdometry(*export_onnx(model, tmp_path / str(use_valid)))
        o = runner.match(runner.encode(x[:1].numpy()), runner.encode(x[1:].numpy()))
        np.testing.assert_allclose(np.asarray(o.weights), default.weights.numpy(), rtol=1e-3, atol=1e-6)


def test_init_from_starts_from_the_weights_with_a_fresh_optimiser(tiny_sim_root, tmp_path):
    from bevfg.errors import ConfigError

    base = train(_cfg(tiny_sim_root, tmp_path / "base", max_steps=3), progress=False)
    cfg = _cfg(tiny_sim_root, tmp_path / "ft", max_steps=1)
    tuned = train(replace(cfg, init_from=str(base), optim=replace(cfg.optim, lr=0.0)), progress=False)
    a, b = load_checkpoint(base), load_checkpoint(tuned)
    assert b["state"]["step"] == 1  # counters start fresh
    for k, v in a["model"].items():  # lr 0: the weights are the base's (batch-norm statistics move)
        if "running" not in k and "num_batches" not in k:
            assert torch.equal(v, b["model"][k]), k
    other = replace(cfg, network_overrides=[*cfg.network_overrides, "c_pv=4"], init_from=str(base))
    with pytest.raises(ConfigError, match="c_pv"):
        train(replace(other, out=str(tmp_path / "bad")), progress=False)


def test_init_from_grows_a_finer_lift_stride_with_zero_new_layers(tiny_sim_root, tmp_path):
    from bevfg.errors import ConfigError

    base = train(_cfg(tiny_sim_root, tmp_path / "base", max_steps=2), progress=False)
    cfg = _cfg(tiny_sim_root, tmp_path / "s2", max_steps=1)
    fine = replace(cfg, network_overrides=[*cfg.network_overrides, "lift_stride=2"], init_from=str(base))
    grown = load_checkpoint(train(replace(fine, optim=replace(fine.optim, lr=0.0)), progress=False))
    assert grown["network_config"]["lift_stride"] == 2
    a = load_checkpoint(base)["model"]
    for k, v in grown["model"].items():
        if k.startswith("image_encoder.fpn.lateral.2."):
            assert k not in a and not v.any(), k  # the new layer starts at zero
        elif "running" not in k and "num_batches" not in k:
            assert torch.equal(v, a[k]), k
    coarse = replace(cfg, network_overrides=[*cfg.network_overrides, "lift_stride=8"], init_from=str(base))
    with pytest.raises(ConfigError, match="do not fit"):  # a coarser stride drops trained layers
        train(replace(coarse, out=str(tmp_path / "s8")), progress=False)


def test_mirrored_pairs_train_on_the_flipped_images_and_labels(tiny_sim_root, tmp_path):
    """A run with every pair mirrored sees other inputs and labels: its first loss differs from a
    plain run's on the same pairs and weights (mirror_batch itself: tests/network/test_mirror.py)."""
    plain = _cfg(tiny_sim_root, tmp_path / "plain", max_steps=1)
    mirrored = replace(plain, out=str(tmp_path / "mirror"), data=replace(plain.data, mirror_prob=1.0))
    train(plain, progress=False)
    train(mirrored, progress=False)
    a, b = _losses(tmp_path / "plain")[0], _losses(tmp_path / "mirror")[0]
    assert a != pytest.approx(b, rel=1e-4), "mirroring changed nothing"
    assert np.isfinite(b)


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[2] / "configs" / "train").glob("*.yaml")))
def test_every_shipped_training_config_loads_strictly(path):
    from network.config import load_network_config
    from network.train_config import load_train_config

    cfg = load_train_config(path)
    load_network_config(cfg.network, cfg.network_overrides)


def test_log_rows_past_the_checkpoint_are_dropped_on_resume(tmp_path):
    # A run killed after step 5 with its last checkpoint at step 3 repeats steps 4-5 when it
    # resumes: their old rows go, so each step is logged once; a fresh start (step 0) keeps none.
    from network.train import _CsvLog

    log = _CsvLog(tmp_path / "log.csv", True)
    for k in range(1, 6):
        log.write({"step": k, "loss": 1.0 / k})
    assert _CsvLog(tmp_path / "log.csv", True).keep_until(3) == 2
    resumed = _CsvLog(tmp_path / "log.csv", True)
    resumed.write({"step": 4, "loss": 0.2})
    assert list(_column(tmp_path, "step")) == [1, 2, 3, 4]
    assert _CsvLog(tmp_path / "log.csv", True).keep_until(0) == 4
    assert len(_column(tmp_path, "step")) == 0 and (tmp_path / "log.csv").read_text().startswith("step,loss")
    (tmp_path / "other.csv").write_text("clip,gap\na,3\n")
    assert _CsvLog(tmp_path / "other.csv", True).keep_until(0) == 0  # no step column: left alone
    assert _CsvLog(tmp_path / "missing.csv", True).keep_until(0) == 0


def test_resume_on_other_sequences_is_refused(tmp_path):
    # A glob that now matches one more sequence than when the run started: resuming is refused,
    # naming the sequence; the same sequences resume.
    from bevfg.errors import ConfigError
    from network.checkpoint import CHECKPOINT_FORMAT
    from network.train import check_same_data

    last = tmp_path / "last.ckpt"
    torch.save({"format": CHECKPOINT_FORMAT, "data": {"train": ["s/40", "s/41"], "val": ["s/20"]}}, last)
    check_same_data(last, {"train": ["s/41", "s/40"], "val": ["s/20"]})
    check_same_data(tmp_path / "none.ckpt", {"train": ["s/40"], "val": []})  # nothing to resume
    with pytest.raises(ConfigError, match=r"2 train sequences .* now gives 3 .*s/42"):
        check_same_data(last, {"train": ["s/40", "s/41", "s/42"], "val": ["s/20"]})
