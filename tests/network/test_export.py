"""ONNX export of encoder and matcher; onnxruntime agrees with torch (both configs)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from bevfg.errors import MissingFileError
from network.config import load_camera, load_network_config
from network.export import export_onnx
from network.model import BEVMaps, BEVOdometryNet
from network.onnx_runner import OnnxMaps, OnnxOdometry

# The paper config is checked at a reduced input (608x192, same layers) to keep CI fast;
# bench/bench_network.py exports and times it at the full 1216x384.
CASES = {
    "cpu": ("cpu", "sim", []),
    "cpu_levers": ("cpu", "sim", ["bev_norm=mass", "desc_center=true", "input_highpass=true", "pitch_ridge=1000"]),
    "paper": ("paper", "kitti", ["image_width=608", "image_height=192"]),
}


def _theta(T):
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


@pytest.fixture(scope="module", params=list(CASES))
def exported(request, tmp_path_factory):
    name, camera, overrides = CASES[request.param]
    cfg = load_network_config(name, overrides)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, load_camera(camera, cfg)).eval()
    out = tmp_path_factory.mktemp(f"onnx_{name}")
    enc, mat = export_onnx(net, out)
    return net, OnnxOdometry(enc, mat), out


@pytest.mark.slow
def test_onnxruntime_agrees_with_torch(exported):
    net, ort_net, _ = exported
    cfg = net.cfg
    rng = np.random.default_rng(1)
    for B in (1, 2) if cfg.backbone == "small" else (2,):  # dynamic batch (exported at B = 2 / 1)
        imgs = rng.random((2 * B, 3, cfg.image_height, cfg.image_width), dtype=np.float32)
        mo = ort_net.encode(imgs)
        with torch.no_grad():
            mt = net.encode(torch.from_numpy(imgs))
        for a, b, name in zip(mo, mt[:3], ("w_pos", "w_valid", "desc"), strict=True):
            np.testing.assert_allclose(a, b.numpy(), atol=1e-4, rtol=1e-4, err_msg=f"{cfg.name} {name}")
        po = ort_net.match(OnnxMaps(*(a[:B] for a in mo)), OnnxMaps(*(a[B:] for a in mo)))
        with torch.no_grad():
            pt = net.match(BEVMaps(*(a[:B] for a in mt[:3])), BEVMaps(*(a[B:] for a in mt[:3])))
        T = pt.T_ij.numpy()
        assert po.T_ij.shape == (B, 3, 3) and po.ok.dtype == np.bool_
        # 1e-4 m / 1e-5 rad for the cpu and paper configs (the bound); the lever config
        # (centred, mass-normalised maps) amplifies float32 rounding of random weights about 5x
        # (the trained shipped model agrees to 1e-5 m / 4e-7 rad on real frames, docs/training.md).
        tol, tol_rad = (5e-4, 5e-5) if cfg.desc_center else (1e-4, 1e-5)
        np.testing.assert_allclose(po.T_ij[:, :2, 2], T[:, :2, 2], atol=tol, err_msg=f"{cfg.name} translation (m)")
        dth = np.angle(np.exp(1j * (_theta(po.T_ij) - _theta(T))))
        assert np.abs(dth).max() < tol_rad, f"{cfg.name} rotation differs by {np.abs(dth).max():.2e} rad"
        np.testing.assert_array_equal(po.ok, pt.ok.numpy())
        np.testing.assert_allclose(po.cov, pt.cov.numpy(), rtol=1e-3, atol=1e-7)
        # Single soft matches amplify float32 rounding by 1/tau = 100 (random weights: flat
        # descriptors); the pose above averages them. 2 mm per match.
        np.testing.assert_allclose(po.kpts_j, pt.kpts_j.numpy(), atol=2e-3)


@pytest.mark.slow
def test_export_writes_metadata_and_runner_checks_input(exported):
    net, ort_net, out = exported
    meta = json.loads((out / "network.json").read_text())
    assert meta["config"]["name"] == net.cfg.name and meta["camera"]["width"] == net.cfg.image_width
    assert ort_net.image_size == (net.cfg.image_width, net.cfg.image_height)
    with pytest.raises(ValueError, match="images must be"):
        ort_net.encode(np.zeros((1, 3, 10, 10), np.float32))


def test_runner_names_missing_files(tmp_path):
    with pytest.raises(MissingFileError, match="ONNX encoder"):
        OnnxOdometry.from_dir(tmp_path)


@pytest.mark.slow
def test_encoder_graph_splats_rows_not_elements(exported):
    """The splat is exported in its row form (ScatterND add), not the per-element
    ScatterElements that took most of ONNX Runtime's encoder time (docs/pipeline.md)."""
    import onnx

    _, _, out = exported
    ops = {n.op_type for n in onnx.load(str(out / "encoder.onnx")).graph.node}
    assert "ScatterND" in ops and "ScatterElements" not in ops, sorted(ops)
