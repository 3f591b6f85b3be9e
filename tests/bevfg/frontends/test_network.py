"""The network front end (bev-dwpvo) on a packaged model: backends, model-card settings."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from bevfg.config import to_dict
from bevfg.data import open_sequence
from bevfg.frontends import make_frontend
from network.calibrate import gap_factor
from network.config import load_network_config
from network.model import BEVOdometryNet
from network.package import package_model
from network.train import CHECKPOINT_FORMAT, camera_to_dict
from tests.conftest import TINY_NET


@pytest.fixture(scope="module")
def packaged(tiny_sim_root, tmp_path_factory):
    """A random-weight tiny model packaged for the tiny sequence's camera, with card settings."""
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", TINY_NET)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, seq.camera.resized(cfg.image_width, cfg.image_height)).eval()
    tmp = tmp_path_factory.mktemp("model")
    state = {
        "format": CHECKPOINT_FORMAT,
        "network_config": to_dict(cfg),
        "camera": camera_to_dict(net.camera),
        "model": net.state_dict(),
        "train_config": {"data": {"pairs": {"max_m": 4.5}}},
    }
    torch.save(state, tmp / "x.ckpt")
    gaps = {"gaps": [1, 2, 3], "factors": [1.0, 2.0, 5.0]}
    out = package_model(tmp / "x.ckpt", tmp / "model", extra_card={"calibration": {"gap_factors": gaps}})
    return seq, out


def test_card_settings_reach_the_front_end(packaged):
    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    assert fe.max_baseline_m == 4.5
    assert fe.describe()["max_baseline_m"] == 4.5
    assert fe.gap_factors == json.loads((model / "model_card.json").read_text())["calibration"]["gap_factors"]


def test_gap_factors_scale_the_covariance(packaged):
    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    codes = [fe.encode(seq.image(k), k, seq.stamps[k]) for k in range(4)]
    base = fe.match(codes[0], codes[1]).cov
    fe.gap_factors = None
    plain = {g: fe.match(codes[0], codes[g]).cov for g in (1, 2, 3)}
    fe.gap_factors = {"gaps": [1, 2, 3], "factors": [1.0, 2.0, 5.0]}
    np.testing.assert_allclose(base, plain[1], rtol=1e-12)
    for g, f in ((2, 2.0), (3, 5.0)):
        np.testing.assert_allclose(fe.match(codes[0], codes[g]).cov, f * plain[g], rtol=1e-12)


def test_gap_factor_interpolates_and_holds_at_the_ends():
    gaps, factors = [3, 6, 9], [1.5, 2.5, 4.0]
    assert gap_factor(gaps, factors, 3) == 1.5
    assert gap_factor(gaps, factors, 1) == 1.5
    assert gap_factor(gaps, factors, 7.5) == pytest.approx(3.25)
    assert gap_factor(gaps, factors, 30) == 4.0


def test_torch_and_onnx_backends_agree(packaged):
    seq, model = packaged
    fe_t = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    fe_o = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    a = [fe_t.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    b = [fe_o.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    ra, rb = fe_t.match(*a), fe_o.match(*b)
    np.testing.assert_allclose(ra.T_ij, rb.T_ij, atol=5e-4)
    assert ra.ok == rb.ok


def test_torch_only_model_dir_then_export_in_place(packaged, tmp_path):
    from bevfg.errors import BevfgError

    seq, model = packaged
    card = json.loads((model / "model_card.json").read_text())
    slim = tmp_path / "slim"
    package_model(model / "model.pt", slim, extra_card={"calibration": card["calibration"]}, onnx=False)
    assert not (slim / "encoder.onnx").exists() and set(
        json.loads((slim / "model_card.json").read_text())["files"]
    ) == {"model.pt"}
    make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="torch")
    with pytest.raises(BevfgError, match="bevfg export"):
        make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="onnx")
    package_model(slim / "model.pt", slim)  # what `bevfg export DIR/model.pt --out DIR` does
    package_model(slim / "model.pt", slim, onnx=False)  # packaging without ONNX removes a stale pair
    assert not (slim / "encoder.onnx").exists() and not (slim / "matcher.onnx").exists()
    package_model(slim / "model.pt", slim)
    again = json.loads((slim / "model_card.json").read_text())
    assert again["calibration"] == card["calibration"]
    assert {"encoder.onnx", "matcher.onnx"} <= set(again["files"])
    assert make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="onnx").gap_factors


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_a_given_attitude_model_is_refused(tiny_sim_root, tmp_path, backend):
    from bevfg.errors import BevfgError

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", [*TINY_NET, "attitude=given"])
    net = BEVOdometryNet(cfg, seq.camera.resized(cfg.image_width, cfg.image_height))
    state = {"format": CHECKPOINT_FORMAT, "network_config": to_dict(cfg), "camera": camera_to_dict(net.camera),
             "model": net.state_dict(), "train_config": {}}  # fmt: skip
    torch.save(state, tmp_path / "x.ckpt")
    with pytest.raises(BevfgError, match="attitude"):
        make_frontend("bev-dwpvo", camera=seq.camera, model=tmp_path / "x.ckpt", backend=backend)
