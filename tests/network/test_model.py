"""BEVOdometryNet end to end (cpu config), pose loss, configs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from bevfg.errors import ConfigError, MissingFileError
from bevfg.geometry import se2
from network.config import NetworkConfig, load_camera, load_network_config, network_config_names
from network.losses import pose_loss
from network.model import BEVMaps, BEVOdometryNet


@pytest.fixture(scope="module")
def cpu_net():
    torch.manual_seed(0)
    cfg = load_network_config("cpu")
    return BEVOdometryNet(cfg, load_camera("sim", cfg))


def _images(B, cfg, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, 3, cfg.image_height, cfg.image_width, generator=g)


@pytest.mark.parametrize("B", [1, 2])
def test_encode_match_shapes(cpu_net, B):
    cfg = cpu_net.cfg
    cpu_net.eval()
    with torch.no_grad():
        maps = cpu_net.encode(_images(B, cfg), return_depth=True)
        assert maps.w_pos.shape == (B, 1, 64, 64) and maps.w_valid.shape == (B, 1, 64, 64)
        assert maps.desc.shape == (B, 248, 64, 64)
        assert maps.depth.shape == (B, cfg.depth_bins, 24, 80)
        torch.testing.assert_close(maps.depth.sum(1), torch.ones(B, 24, 80))
        assert 0 <= maps.w_valid.min() and maps.w_valid.max() <= 1
        assert cpu_net.encode(_images(B, cfg)).depth is None
        est = cpu_net.match(maps, maps)
    N = cfg.num_keypoints
    assert est.T_ij.shape == (B, 3, 3) and est.cov.shape == (B, 3, 3) and est.ok.shape == (B,)
    assert est.kpts_i.shape == (B, N, 2) and est.kpts_j.shape == (B, N, 2) and est.weights.shape == (B, N)
    assert est.ok.dtype == torch.bool
    # (An untrained net's self-match is not the identity: its BEV has large featureless areas.)
    assert torch.isfinite(est.T_ij).all() and torch.isfinite(est.cov).all()
    np.testing.assert_allclose(torch.linalg.det(est.T_ij[:, :2, :2]).numpy(), 1.0, atol=1e-5)


def test_forward_backward_reaches_every_stage(cpu_net):
    cfg = cpu_net.cfg
    cpu_net.train()
    cpu_net.zero_grad()
    out = cpu_net(_images(2, cfg, 1), _images(2, cfg, 2))
    loss, parts = pose_loss(out.T_ij, torch.as_tensor(se2([1.0, 2.0], [0.1, 0.0], [0.05, -0.1]), dtype=torch.float32))
    loss.backward()
    assert set(parts) == {"tx", "ty", "theta"}
    for name in (
        "image_encoder.backbone.stem.0.weight",
        "lift.depth_head.weight",
        "lift.context_head.weight",
        "lift.prior_strength",
        "head.encoders.0.0.weight",
        "head.pos_decoder.out.weight",
        "head.valid_decoder.out.weight",
    ):
        g = dict(cpu_net.named_parameters())[name].grad
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0, f"no gradient reaches {name}"
    cpu_net.eval()


def test_use_valid_false_ignores_validity(cpu_net):
    cfg = cpu_net.cfg
    cpu_net.eval()
    with torch.no_grad():
        m = cpu_net.encode(_images(2, cfg))
        mi = BEVMaps(m.w_pos[:1], m.w_valid[:1], m.desc[:1])
        mj = BEVMaps(m.w_pos[1:], m.w_valid[1:], m.desc[1:])
        a = cpu_net.match(mi, mj, use_valid=False)
        b = cpu_net.match(mi._replace(w_valid=torch.rand_like(mi.w_valid)), mj, use_valid=False)
        c = cpu_net.match(mi, mj)
    torch.testing.assert_close(a.T_ij, b.T_ij)
    torch.testing.assert_close(a.weights, a.score)
    assert not torch.allclose(c.weights, a.weights)


def test_gct_uses_given_rotation_for_translation(cpu_net):
    cfg = cpu_net.cfg
    cpu_net.eval()
    with torch.no_grad():
        m = cpu_net.encode(_images(2, cfg, 3))
        mi = BEVMaps(m.w_pos[:1], m.w_valid[:1], m.desc[:1])
        mj = BEVMaps(m.w_pos[1:], m.w_valid[1:], m.desc[1:])
        free = cpu_net.match(mi, mj)
        R_free = free.T_ij[:, :2, :2]
        same = cpu_net.match(mi, mj, R_ij_gt=R_free.clone())
        th = 0.3
        R_gt = torch.tensor([[[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]])
        gct = cpu_net.match(mi, mj, R_ij_gt=R_gt)
    torch.testing.assert_close(same.T_ij, free.T_ij, atol=1e-5, rtol=0)  # given = solved rotation: unchanged
    torch.testing.assert_close(gct.T_ij[:, :2, :2], R_free)  # rotation stays the prediction
    assert not torch.allclose(gct.T_ij[:, :2, 2], free.T_ij[:, :2, 2], atol=1e-3)
    # translation = the weighted optimum under R_gt: t_ij = p_bar - R_ij q_bar
    w = free.weights / free.weights.sum()
    p_bar = (w[..., None] * free.kpts_i).sum(1)
    q_bar = (w[..., None] * free.kpts_j).sum(1)
    torch.testing.assert_close(gct.T_ij[:, :2, 2], p_bar - (R_gt @ q_bar[..., None])[..., 0], atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="R_ij_gt"):
        cpu_net.match(mi, mj, R_ij_gt=torch.eye(2))


def test_bad_image_size_is_rejected(cpu_net):
    with pytest.raises(ValueError, match=r"\(B, 3, 96, 320\)"):
        cpu_net.encode(torch.rand(1, 3, 192, 640))


def test_float64_and_set_camera(cpu_net):
    cfg = cpu_net.cfg
    net = BEVOdometryNet(cfg, load_camera("sim", cfg)).double().eval()
    with torch.no_grad():
        m = net.encode(_images(1, cfg).double())
        assert m.desc.dtype == torch.float64
        assert net.match(m, m).T_ij.dtype == torch.float64
        before = net.lift.point_idx.clone()
        net.set_camera(load_camera("sim", cfg, ["pitch_deg=6.0"]))
        assert not torch.equal(before, net.lift.point_idx)
        net.encode(_images(1, cfg).double())
    with pytest.raises(ConfigError, match="expects 320x96"):
        net.set_camera(load_camera("sim"))


def test_pose_loss_known_answer_and_wrap():
    T_gt = torch.as_tensor(se2([1.0, 0.0], [2.0, 0.0], [math.pi - 0.05, 0.0]))
    T_pred = torch.as_tensor(se2([1.5, 0.0], [1.0, -0.2], [-math.pi + 0.05, 0.1]))
    loss, parts = pose_loss(T_pred, T_gt, alpha=10.0)
    # pair 0: 0.5 + 1.0 + 10 * 0.1 (wrapped across pi); pair 1: 0 + 0.2 + 10 * 0.1
    np.testing.assert_allclose(loss.item(), ((0.5 + 1.0 + 1.0) + (0.2 + 1.0)) / 2, atol=1e-9)
    np.testing.assert_allclose(parts["theta"].item(), 0.1, atol=1e-9)
    assert pose_loss(T_gt, T_gt)[0].item() == 0.0
    with pytest.raises(ValueError):
        pose_loss(T_pred[:, :2], T_gt[:, :2])


def test_every_named_config_loads_and_builds_indices():
    names = network_config_names()
    for required in ("cpu", "cpu_noprior", "paper", "paper_grid02", "paper_grid08"):
        assert required in names
    for name in names:
        cfg = load_network_config(name)
        assert cfg.desc_dim == 248, name
        cam = load_camera("kitti" if cfg.backbone == "resnet50" else "sim", cfg)
        from network.frustum import voxel_indices

        vi = voxel_indices(cam, cfg)
        assert len(vi.point) > 1000, f"{name}: almost nothing of the frustum lands in the grid"


def test_config_errors_name_the_problem(tmp_path):
    with pytest.raises(MissingFileError, match="known: "):
        load_network_config("no_such_config")
    with pytest.raises(ConfigError, match="unknown key 'lift_strid'"):
        load_network_config("cpu", ["lift_strid=8"])
    with pytest.raises(ConfigError, match="lift_stride"):
        load_network_config("cpu", ["lift_stride=3"])
    with pytest.raises(ConfigError, match="multiple of 16"):
        load_network_config("cpu", ["x_max=24.0"])
    assert load_network_config("cpu", ["lift_stride=8"]).feature_size == (12, 40)
    p = tmp_path / "mine.yaml"
    p.write_text("name: mine\nblock: 16\n")
    assert load_network_config(p).num_keypoints == (64 // 16) ** 2
    assert dataclasses.replace(NetworkConfig(), cell=0.8, x_max=51.2, y_min=-25.6, y_max=25.6).bev_rows == 64
