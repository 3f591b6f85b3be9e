"""Per-frame attitude (network ``attitude``): the levelled lift, the attitude head, its training."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from bevfg.types import Camera
from network.config import NetworkConfig, load_camera
from network.dataset import frame_attitude
from network.frustum import attitude_rotation, ground_log_prior_torch
from network.lift_splat import LiftSplat
from tests.network.test_lift_splat import TINY

CFG = dataclasses.replace(TINY, depth_prior="ground", depth_max=30.0, depth_bins=57)


def _rot(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """The simulator's body rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _lift(cfg: NetworkConfig, cam: Camera, seed: int = 0) -> LiftSplat:
    torch.manual_seed(seed)
    return LiftSplat(cfg, cam, in_channels=5).eval()


def test_frame_attitude_inverts_the_simulators_rotation_and_levels_the_body():
    rng = np.random.default_rng(3)
    ypr = np.c_[rng.uniform(-3, 3, 6), rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.05, 0.05, 6)]
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, :3] = [_rot(*a) for a in ypr]
    seq = SimpleNamespace(gt_poses=poses, root="stub")
    att = frame_attitude(seq, np.arange(6))
    np.testing.assert_allclose(att, ypr[:, 1:], atol=1e-12)
    R = attitude_rotation(torch.from_numpy(att)).numpy()
    for k, (yaw, _, _) in enumerate(ypr):
        np.testing.assert_allclose(R[k], _rot(-yaw, 0, 0) @ poses[k, :3, :3], atol=1e-12)  # yaw removed
    nose = attitude_rotation(torch.tensor([[0.1, 0.0]], dtype=torch.float64))[0].numpy() @ [1.0, 0, 0]
    assert nose[2] < 0  # a positive pitch tips the nose down


def test_frame_attitude_needs_ground_truth():
    from bevfg.errors import ConfigError

    with pytest.raises(ConfigError, match="no ground-truth poses"):
        frame_attitude(SimpleNamespace(gt_poses=None, root="seqdir"), [0])


@pytest.mark.parametrize("bev_norm", ["none", "count", "mass"])
def test_zero_attitude_lifts_as_the_precomputed_indices(bev_norm):
    cfg = dataclasses.replace(CFG, bev_norm=bev_norm)
    lift = _lift(cfg, load_camera("sim", cfg))
    feat = torch.randn(3, 5, *cfg.feature_size)
    with torch.no_grad():
        b0, d0 = lift(feat)
        b1, d1 = lift(feat, torch.zeros(3, 2))
    torch.testing.assert_close(d1, d0)
    torch.testing.assert_close(b1, b0)


@pytest.mark.parametrize("bev_norm", ["none", "mass"])
def test_attitude_lifts_as_a_camera_mounted_at_that_attitude(bev_norm):
    """Lifting frame b at (pitch, roll) equals lifting with a camera whose mount carries that rotation."""
    cfg = dataclasses.replace(CFG, bev_norm=bev_norm)
    cam = load_camera("sim", cfg)
    # the largest attitudes the lift takes (3 deg): the candidate points' margin must hold them
    att = torch.tensor([[0.02, 0.0], [-0.015, 0.01], [0.0, -0.02], [0.0523, 0.0], [-0.0523, 0.0523]])
    att = att.double()
    feat = torch.randn(len(att), 5, *cfg.feature_size)
    lift = _lift(cfg, cam)
    with torch.no_grad():
        bev, depth = lift(feat, att.float())
        for b in range(len(att)):
            L = np.eye(4)
            L[:3, :3] = attitude_rotation(att[b : b + 1].float().double())[0].numpy()
            mounted = _lift(cfg, Camera(cam.K, L @ cam.T_body_cam, cam.width, cam.height))
            mounted.load_state_dict(lift.state_dict())
            ref_bev, ref_depth = mounted(feat[b : b + 1])
            torch.testing.assert_close(depth[b : b + 1], ref_depth)
            torch.testing.assert_close(bev[b : b + 1], ref_bev, atol=1e-5, rtol=1e-4)
    assert not torch.allclose(bev[0], bev[2])  # the attitudes do move the BEV


def test_pitching_down_brings_the_ground_prior_nearer():
    lift = _lift(CFG, load_camera("sim", CFG))
    with torch.no_grad():
        R, centre = lift.levelled_geometry(torch.tensor([[0.0, 0.0], [0.01, 0.0]]))
        prior = lift.levelled_prior(lift.levelled_rays(R), centre)  # (2, D, Hf, Wf)
    d = torch.as_tensor(CFG.depth_values(), dtype=prior.dtype)
    ground = (prior[0] < 0).any(0)  # pixels with a ground prior in range
    peak0, peak1 = d[prior[0].argmax(0)][ground], d[prior[1].argmax(0)][ground]
    assert (peak1 <= peak0).all() and (peak1 < peak0).any()


def test_ground_prior_torch_interpolates_the_bin_spacing_as_numpy():
    cfg = dataclasses.replace(CFG, depth_spacing="inverse", depth_prior_sigma_rel=0.001)
    d = cfg.depth_values()
    dg = np.array([[2.3, 7.7, 15.2, np.inf]])
    got = ground_log_prior_torch(cfg, torch.from_numpy(dg)).numpy()  # (D, 1, 4)
    spacing = np.gradient(d)
    for k, g in enumerate(dg[0, :3]):
        sigma = max(0.001 * g, np.interp(g, d, spacing))  # the bin spacing wins at this sigma_rel
        want = np.maximum(-0.5 * ((d - g) / sigma) ** 2, cfg.depth_prior_floor)
        np.testing.assert_allclose(got[:, 0, k], want, rtol=1e-12)
    assert (got[:, 0, 3] == 0).all()  # no ground in range: no prior


def test_attitude_must_be_b_by_2():
    lift = _lift(CFG, load_camera("sim", CFG))
    with pytest.raises(ValueError, match=r"\(B, 2\)"):
        lift(torch.randn(2, 5, *CFG.feature_size), torch.zeros(2, 3))


def _tiny_model(attitude: str):
    from network.config import load_network_config
    from network.model import BEVOdometryNet
    from tests.conftest import TINY_NET

    cfg = load_network_config("cpu", [*TINY_NET, f"attitude={attitude}"])
    cam = load_camera("sim", cfg)
    return BEVOdometryNet(cfg, cam).eval(), cfg


def test_given_attitude_model_needs_the_attitude_and_the_head_model_reports_its_estimate():
    net, cfg = _tiny_model("given")
    x = torch.rand(2, 3, cfg.image_height, cfg.image_width)
    with pytest.raises(ValueError, match="given attitude"):
        net.encode(x)
    assert net.encode(x, attitude=torch.zeros(2, 2)).attitude is None
    head, _ = _tiny_model("learned")
    maps = head.encode(x)
    assert maps.attitude.shape == (2, 2)
    torch.testing.assert_close(maps.attitude, torch.zeros(2, 2))  # starts at the nominal mount
    est = head(x[:1], x[1:], attitude=torch.zeros(2, 2))
    assert est.attitude.shape == (2, 2)


def test_the_attitude_head_model_exports_to_onnx(tmp_path):
    from network.export import export_onnx
    from network.onnx_runner import OnnxOdometry

    net, cfg = _tiny_model("learned")
    torch.manual_seed(1)
    with torch.no_grad():  # a head that moves the lift
        net.attitude_head.mlp[-1].weight.normal_(0.0, 0.5)
        net.attitude_head.mlp[-1].bias.copy_(torch.tensor([1.0, -0.5]))
    enc, match = export_onnx(net, tmp_path)
    x = torch.rand(2, 3, cfg.image_height, cfg.image_width)
    with torch.no_grad():
        want = net.encode(x)
    assert want.attitude.abs().min() > 1e-3
    ort = OnnxOdometry(enc, match)
    assert not ort.needs_attitude
    got = ort.encode(x.numpy())
    np.testing.assert_allclose(got[2], want.desc.numpy(), atol=2e-4, rtol=1e-3)
    np.testing.assert_allclose(got[0], want.w_pos.numpy(), atol=2e-4, rtol=1e-3)
    one = ort.encode(x[1:].numpy())  # another batch size than the export's
    np.testing.assert_allclose(one[2], want.desc[1:].numpy(), atol=2e-4, rtol=1e-3)
    with pytest.raises(ValueError, match="images only"):
        ort.encode(x.numpy(), attitude=np.zeros((2, 2)))


def test_a_given_attitude_model_exports_with_an_attitude_input(tmp_path):
    from network.export import export_onnx
    from network.onnx_runner import OnnxOdometry

    net, cfg = _tiny_model("given")
    enc, match = export_onnx(net, tmp_path)
    ort = OnnxOdometry(enc, match)
    assert ort.needs_attitude
    x = torch.rand(3, 3, cfg.image_height, cfg.image_width)
    att = torch.tensor([[0.02, -0.01], [-0.03, 0.0], [0.0, 0.015]])  # within the +-3 deg clamp
    with torch.no_grad():
        want = net.encode(x, attitude=att)
        level = net.encode(x, attitude=torch.zeros(3, 2))
    assert (want.desc - level.desc).abs().max() > 1e-3  # the attitude moves the maps
    got = ort.encode(x.numpy(), attitude=att.numpy())
    np.testing.assert_allclose(got[2], want.desc.numpy(), atol=2e-4, rtol=1e-3)
    np.testing.assert_allclose(got[1], want.w_valid.numpy(), atol=2e-4, rtol=1e-3)
    one = ort.encode(x[2:].numpy(), attitude=att[2:].numpy())
    np.testing.assert_allclose(one[2], want.desc[2:].numpy(), atol=2e-4, rtol=1e-3)
    with pytest.raises(ValueError, match="attitude"):
        ort.encode(x.numpy())
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        ort.encode(x.numpy(), attitude=np.zeros((2, 2)))


def test_a_new_attitude_head_keeps_its_init_when_fine_tuning():
    from network.checkpoint import load_grown

    old, _ = _tiny_model("none")
    new, _ = _tiny_model("learned")
    added = load_grown(new, old.state_dict())
    assert added and all(k.startswith("attitude_head.") for k in added)
    assert new.attitude_head.conv[0].weight.abs().sum() > 0  # not zeroed like a grown FPN lateral
    torch.testing.assert_close(new.lift.depth_head.weight, old.lift.depth_head.weight)


@pytest.mark.slow
def test_training_the_attitude_head_lowers_its_error(tiny_sim_root, tmp_path):
    from bevfg.data import open_sequence
    from network.checkpoint import model_from_checkpoint
    from network.heldout import predict_steps
    from network.train import train
    from tests.network.test_train import _cfg, _column

    cfg = _cfg(tiny_sim_root, tmp_path / "run", max_steps=40, attitude_weight=1.0)
    cfg = dataclasses.replace(cfg, network_overrides=(*cfg.network_overrides, "attitude=learned"))
    final = train(cfg, progress=False)
    a = _column(tmp_path / "run", "attitude")
    assert len(a) == 40 and np.isfinite(a).all()
    assert a[-8:].mean() < a[:3].mean(), f"attitude loss did not fall: {a[:3].mean():.4f} -> {a[-8:].mean():.4f}"
    model, _ = model_from_checkpoint(final)
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    frames, own = predict_steps(model, seq, stride=4)
    _, oracle = predict_steps(model, seq, stride=4, attitude="true")
    _, gyro = predict_steps(model, seq, stride=4, attitude="gyro")
    _, nominal = predict_steps(model, seq, stride=4, attitude="nominal")
    _, imu = predict_steps(model, seq, stride=4, attitude="imu")  # the sequence's own imu.csv
    assert own.shape == oracle.shape == gyro.shape == nominal.shape == imu.shape == (len(frames) - 1, 3, 3)
    assert not np.allclose(own, oracle)  # the head's estimate, not the truth, lifts by default
    assert not np.allclose(own, nominal) and not np.allclose(oracle, gyro)
    assert not np.allclose(imu, gyro) and not np.allclose(imu, oracle)


def test_attitude_weight_must_match_the_network(tiny_sim_root, tmp_path):
    from bevfg.errors import ConfigError
    from network.train import train
    from tests.network.test_train import _cfg

    with pytest.raises(ConfigError, match="attitude_weight"):
        train(_cfg(tiny_sim_root, tmp_path / "a", max_steps=1, attitude_weight=1.0), progress=False)
    cfg = _cfg(tiny_sim_root, tmp_path / "b", max_steps=1)
    cfg = dataclasses.replace(cfg, network_overrides=(*cfg.network_overrides, "attitude=learned"))
    with pytest.raises(ConfigError, match="attitude_weight"):
        train(cfg, progress=False)
