"""`bevfg adapt`: a tiny adaptation lowers the error against its pseudo-labels, resumes, writes a
model directory the network front end runs; refusals before any work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bevfg.cli import main
from bevfg.config import from_dict
from bevfg.pipeline.adapt import AdaptConfig, adapt
from network.checkpoint import load_checkpoint
from network.train import train
from network.train_config import TrainConfig
from tests.conftest import TINY_NET

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def tiny_model(tiny_sim_root, tmp_path_factory) -> Path:
    """A tiny network trained for one step on the tiny world (a poor model to adapt)."""
    out = tmp_path_factory.mktemp("tiny_model")
    seq = str(tiny_sim_root / "sequences" / "00")
    cfg = from_dict(
        TrainConfig,
        {
            "network": "cpu",
            "network_overrides": TINY_NET,
            "data": {
                "train": [seq],
                "val": [],
                "pairs": {"min_m": 0.5, "max_m": 4.0, "max_gap": 10},
                "pairs_per_epoch": 4,
            },
            "optim": {"batch_size": 4, "lr": 3e-3, "max_steps": 1},
            "seed": 3,
            "out": str(out),
            "val_every": 0,
            "threads": 1,
        },
    )
    return train(cfg, progress=False)


@pytest.mark.slow
def test_tiny_adaptation_lowers_the_pseudo_label_error_and_resumes(tiny_model, tiny_sim_root, tmp_path):
    seq = tiny_sim_root / "sequences" / "00"
    out = tmp_path / "adapted"
    cfg = dict(steps=24, lr=3e-3, match_ce_weight=0.5, eval_pairs=8, onnx=False, threads=1, checkpoint_every=8)
    cfg.update(augment=False)
    rec = adapt(tiny_model, [str(seq)], out, from_dict(AdaptConfig, cfg), progress=False).record
    assert rec["labels"] == {str(seq): "speed"} and rec["steps"] == 24 and rec["ground_truth_used"] is False
    before, after = rec["before"], rec["after"]
    # a one-step tiny network learns slowly: 24 steps take ~13 % off its error (seeded, deterministic)
    assert after["trans_err_m"] < 0.95 * before["trans_err_m"], (before, after)
    assert after["forward_ratio"] > before["forward_ratio"], (before, after)
    card = json.loads((out / "model_card.json").read_text())
    assert card["adapted"]["after"] == after and card["adapted"]["from"] == str(tiny_model)
    assert card["training"]["data"]["train"] == [str(seq)]

    # the same command with more steps continues from the last checkpoint; the "before" is the source's
    rec2 = adapt(tiny_model, [str(seq)], out, from_dict(AdaptConfig, {**cfg, "steps": 28}), progress=False).record
    assert rec2["before"] == before and rec2["steps"] == 28
    assert load_checkpoint(out / "train" / "final.ckpt")["state"]["step"] == 28

    # the model directory runs as a front end on the sequence's camera
    from bevfg.data import open_sequence
    from bevfg.frontends.network import NetworkFrontEnd

    s = open_sequence(seq)
    fe = NetworkFrontEnd(s.camera, out, backend="torch")
    a, b = fe.encode(s.image(0), 0, 0.0), fe.encode(s.image(3), 3, 0.3)
    assert np.isfinite(fe.match(a, b).T_ij).all()
    # and its card puts the camera it was adapted on inside its domain (--frontend auto takes it)
    from bevfg.pipeline.domain import check_domain, image_is_grey, model_domain

    checks = check_domain(model_domain(out), s.camera, s.kind, image_is_grey(s.image(0)))
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]


def test_speed_labels_on_a_clip_without_a_speed_log_are_refused(kitti06_snippet, tmp_path, capsys):
    out = tmp_path / "a"
    argv = [
        "adapt",
        str(REPO / "models" / "bevdwpvo-cpu"),
        str(kitti06_snippet),
        "--out",
        str(out),
        "--labels",
        "speed",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(kitti06_snippet) in err and "has no speed log" in err and "--labels geometric" in err
    assert not (out / "train").exists()


def test_an_out_holding_another_adaptation_is_refused(tiny_sim_root, tmp_path):
    out = tmp_path / "a"
    out.mkdir()
    seq = str(tiny_sim_root / "sequences" / "00")
    (out / "adapt.json").write_text(json.dumps({"from": "other", "sequences": [seq], "labels": {seq: "speed"}}))
    from bevfg.errors import BevfgError

    with pytest.raises(BevfgError, match="OUT holds an adaptation with other from"):
        adapt(REPO / "models" / "bevdwpvo-cpu", [seq], out, AdaptConfig(), progress=False)


def test_overrides_are_checked_strictly(tmp_path, capsys):
    argv = ["adapt", str(REPO / "models" / "bevdwpvo-cpu"), str(tmp_path), "--out", str(tmp_path / "o"), "stepz=3"]
    assert main(argv) == 2
    assert "stepz" in capsys.readouterr().err
