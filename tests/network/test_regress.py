"""The "BEV + CNNs + MLPs" baseline head (network/regress.py, pose_head=regress)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from bevfg.config import from_dict
from bevfg.errors import BevfgError, ConfigError
from network.config import load_camera, load_network_config
from network.export import export_onnx
from network.model import BEVOdometryNet
from network.onnx_runner import OnnxOdometry
from network.regress import RegressHead, regress_nll
from network.train import train
from network.train_config import TrainConfig
from tests.conftest import TINY_NET

REGRESS = ["bev_norm=mass", "input_highpass=true", "pose_head=regress"]


def _net(overrides=(), seed=0) -> BEVOdometryNet:
    cfg = load_network_config("cpu", [*REGRESS, *overrides])
    torch.manual_seed(seed)
    net = BEVOdometryNet(cfg, load_camera("sim", cfg))
    with torch.no_grad():  # the output layers start at zero: give them something to carry
        for layer in (net.regressor.pose, net.regressor.log_var):
            layer.weight.normal_(0.0, 0.05)
            layer.bias.normal_(0.0, 0.5)
    return net.eval()


def test_nll_is_minimal_at_the_squared_error_and_trains_only_the_variance():
    xi_gt = torch.zeros(1, 3)
    xi = torch.tensor([[0.3, -0.2, 0.05]], requires_grad=True)
    grid = torch.linspace(-8, 2, 2001)
    vals = torch.stack([regress_nll(xi, torch.full((1, 3), float(g)), xi_gt) for g in grid])
    # Each axis' term is 0.5 (e^2 / v + log v): minimal at log v = log e^2 for every axis at once
    # only if the errors are equal, so check one axis with the others held at their optimum.
    e2 = torch.tensor([0.09, 0.04, 0.0025])
    best = []
    for a in range(3):
        nll = torch.stack([regress_nll(xi, _lv(e2, a, g), xi_gt) for g in grid])
        best.append(float(grid[torch.argmin(nll)]))
    np.testing.assert_allclose(best, torch.log(e2).numpy(), atol=0.01)
    assert torch.all(torch.isfinite(vals))
    lv = torch.zeros(1, 3, requires_grad=True)
    regress_nll(xi, lv, xi_gt).backward()
    assert xi.grad is None or torch.all(xi.grad == 0)  # the pose receives nothing
    assert torch.all(lv.grad != 0)


def _lv(e2, axis, value):
    lv = torch.log(e2).clone()
    lv[axis] = value
    return lv[None]


def test_nll_wraps_the_angle_error():
    lv = torch.zeros(1, 3)
    a = regress_nll(torch.tensor([[0.0, 0.0, np.pi - 0.01]]), lv, torch.tensor([[0.0, 0.0, -np.pi + 0.01]]))
    b = regress_nll(torch.tensor([[0.0, 0.0, 0.02]]), lv, torch.zeros(1, 3))
    torch.testing.assert_close(a, b)


def test_head_gradcheck():
    torch.manual_seed(0)
    head = RegressHead(4, 16, 16, widths=(4, 4, 4, 4), hidden=8, norm="group").double()
    for layer in (head.pose, head.log_var):
        torch.nn.init.normal_(layer.weight, 0.0, 0.3)
    a = torch.randn(2, 4, 16, 16, dtype=torch.float64, requires_grad=True)
    b = torch.randn(2, 4, 16, 16, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, y: head(x, y)[0], (a, b), eps=1e-6, atol=1e-5)


def test_match_returns_regressed_pose_diagonal_covariance_and_no_keypoints():
    net = _net()
    x = torch.rand(2, 3, 96, 320)
    with torch.no_grad():
        mi, mj = net.encode(x), net.encode(x.flip(0))
        est = net.match(mi, mj)
        xi, log_var = net.regressor(mi.desc, mj.desc)
        gct = net.match(mi, mj, R_ij_gt=torch.eye(2).expand(2, 2, 2), use_valid=False)
    assert est.T_ij.shape == (2, 3, 3) and est.kpts_i.shape == (2, 0, 2) and est.weights.shape == (2, 0)
    torch.testing.assert_close(est.T_ij[:, :2, 2], xi[:, :2])
    torch.testing.assert_close(torch.atan2(est.T_ij[:, 1, 0], est.T_ij[:, 0, 0]), xi[:, 2])
    cov = est.cov
    torch.testing.assert_close(cov, torch.diag_embed(torch.diagonal(cov, dim1=1, dim2=2)))
    cfg = net.cfg
    floor = torch.tensor([cfg.cov_floor_xy, cfg.cov_floor_xy, cfg.cov_floor_theta]) ** 2
    torch.testing.assert_close(torch.diagonal(cov, dim1=1, dim2=2), cfg.cov_scale * torch.exp(log_var) + floor)
    assert est.ok.all()
    torch.testing.assert_close(gct.T_ij, est.T_ij)  # GCT / validity switches do not apply


def test_onnx_agrees_with_torch(tmp_path):
    net = _net(seed=3)
    enc, mat = export_onnx(net, tmp_path)
    runner = OnnxOdometry(enc, mat)
    x = torch.rand(1, 3, 96, 320)
    y = torch.rand(1, 3, 96, 320)
    with torch.no_grad():
        est = net.match(net.encode(x), net.encode(y))
    o = runner.match(runner.encode(x.numpy()), runner.encode(y.numpy()))
    assert np.abs(est.T_ij.numpy()).max() > 1e-3  # a non-trivial pose
    np.testing.assert_allclose(np.asarray(o.T_ij), est.T_ij.numpy(), atol=5e-4)
    np.testing.assert_allclose(np.asarray(o.cov), est.cov.numpy(), rtol=1e-3, atol=1e-7)
    assert np.asarray(o.kpts_i).shape == (1, 0, 2)


def _train_cfg(root, out, **optim) -> TrainConfig:
    seq = str(root / "sequences" / "00")
    return from_dict(
        TrainConfig,
        {
            "network": "cpu",
            "network_overrides": [*TINY_NET, "pose_head=regress"],
            "data": {
                "train": [seq],
                "val": [seq],
                "pairs": {"min_m": 0.5, "max_m": 4.0, "max_gap": 10, "rot_prob": 0.3},
                "pairs_per_epoch": 8,
                "val_pairs": 8,
                "augment": True,
            },
            "optim": {"batch_size": 4, "lr": 3e-3, "gkp_steps": 0, "gct_steps": 0, **optim},
            "seed": 7,
            "out": str(out),
            "checkpoint_every": 100,
            "val_every": 0,
            "log_every": 1,
            "threads": 1,
        },
    )


@pytest.mark.slow
def test_regress_trains_with_the_same_trainer(tiny_sim_root, tmp_path):
    train(_train_cfg(tiny_sim_root, tmp_path / "run", max_steps=40, lr=1e-2), progress=False)
    with open(tmp_path / "run" / "log.csv") as f:
        rows = list(csv.DictReader(f))
    pose = np.array([float(r["tx"]) + float(r["ty"]) + 10 * float(r["theta"]) for r in rows])
    nll = np.array([float(r["nll"]) for r in rows])
    assert len(rows) == 40
    assert pose[-8:].mean() < 0.6 * pose[:4].mean(), f"pose loss {pose[:4].mean():.3f} -> {pose[-8:].mean():.3f}"
    assert nll[-8:].mean() < nll[:4].mean()  # the variances learn the error scale


def test_regress_rejects_match_losses(tiny_sim_root, tmp_path):
    with pytest.raises(ConfigError, match="pose_head=regress"):
        train(_train_cfg(tiny_sim_root, tmp_path / "run", max_steps=1, match_ce_weight=0.5), progress=False)


def test_frontends_refuse_the_other_head(tmp_path):
    from bevfg.config import to_dict
    from bevfg.frontends import make_frontend
    from network.checkpoint import CHECKPOINT_FORMAT, camera_to_dict
    from network.package import package_model

    net = _net()
    ckpt = tmp_path / "regress.ckpt"
    state = {"network_config": to_dict(net.cfg), "camera": camera_to_dict(net.camera), "model": net.state_dict()}
    torch.save({"format": CHECKPOINT_FORMAT, **state}, ckpt)
    model_dir = package_model(ckpt, tmp_path / "model")
    fe = make_frontend("bev-regress", camera=net.camera, model=model_dir, backend="onnx")
    assert fe.has_covariance and fe.metric_scale
    with pytest.raises(BevfgError, match="--frontend bev-regress"):
        make_frontend("bev-dwpvo", camera=net.camera, model=model_dir, backend="torch")
