"""The paper config (ResNet-50 + FPN, 1216x384) runs forward and backward on CPU at batch 1."""

from __future__ import annotations

import pytest
import torch

from bevfg.geometry import se2
from network.config import load_camera, load_network_config
from network.losses import pose_loss
from network.model import BEVOdometryNet


@pytest.mark.slow
def test_paper_config_forward_backward_batch1():
    cfg = load_network_config("paper")
    assert (cfg.image_width, cfg.image_height, cfg.depth_bins, cfg.c_pv) == (1216, 384, 112, 80)
    assert (cfg.bev_rows, cfg.bev_cols, cfg.num_keypoints, cfg.desc_dim) == (128, 128, 256, 248)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, load_camera("kitti", cfg)).train()
    n_params = sum(p.numel() for p in net.parameters())
    assert 25e6 < n_params < 40e6, n_params  # ResNet-50 (23.5M without fc) + FPN + heads + UNet
    g = torch.Generator().manual_seed(0)
    img_i, img_j = (torch.rand(1, 3, 384, 1216, generator=g) for _ in range(2))
    out = net(img_i, img_j)
    loss, _ = pose_loss(out.T_ij, torch.as_tensor(se2(1.0, 0.0, 0.02), dtype=torch.float32)[None])
    loss.backward()
    assert torch.isfinite(loss)
    grads = [p.grad for p in net.parameters() if p.requires_grad]
    assert all(gr is not None and torch.isfinite(gr).all() for gr in grads)
    assert net.image_encoder.backbone.conv1.weight.grad.abs().sum() > 0
