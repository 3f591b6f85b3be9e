"""The forward-motion levers: mass-normalised BEV, centred descriptors, high-pass input."""

from __future__ import annotations

import torch

from network.config import load_camera, load_network_config
from network.model import BEVOdometryNet


def _net(*overrides):
    cfg = load_network_config("cpu", list(overrides))
    torch.manual_seed(0)
    return BEVOdometryNet(cfg, load_camera("sim", cfg)).eval()


def test_mass_norm_removes_the_field_of_view_shape():
    net = _net("bev_norm=mass")
    feat = net.image_encoder(torch.rand(2, 3, net.cfg.image_height, net.cfg.image_width))
    with torch.no_grad():
        bev, depth = net.lift(feat)
    from network.lift_splat import voxel_pooling

    L = net.lift
    ones = torch.ones_like(feat[:, :1])
    mass = voxel_pooling(depth, ones, L.point_idx, L.pixel_idx, L.cell_idx, bev.shape[-2] * bev.shape[-1])
    visible = (mass > net.cfg.bev_mass_min).view(2, 1, *bev.shape[-2:])
    assert visible.float().mean() > 0.2  # the camera sees a good part of the grid
    assert torch.all(bev.masked_select(~visible.expand_as(bev)) == 0)  # unseen cells carry nothing
    means = (bev * visible).sum((-2, -1)) / visible.sum((-2, -1))
    assert means.abs().max() < 1e-4  # each channel is centred over the visible cells


def test_highpass_input_ignores_brightness_and_desc_center_keeps_shapes():
    net = _net("input_highpass=true", "desc_center=true")
    x = torch.rand(1, 3, net.cfg.image_height, net.cfg.image_width)
    with torch.no_grad():
        a, b = net.encode(x), net.encode(x + 0.2)  # a brightness offset is removed by the high-pass
        est = net.match(a, b)
    torch.testing.assert_close(a.desc, b.desc, atol=1e-4, rtol=1e-4)
    assert est.T_ij.shape == (1, 3, 3) and torch.isfinite(est.cov).all()
