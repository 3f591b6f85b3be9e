"""Depth supervision: depth-bin targets, the cross-entropy, and training with it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from network.losses import depth_bin_targets, depth_ce

BINS = np.array([2.0, 3.0, 4.0, 5.0])  # 1 m bins, centres 2..5 m


def test_targets_take_the_nearest_bin_of_each_blocks_median():
    d = np.full((4, 6), np.nan)  # feature map 2 x 3, blocks of 2 x 2 pixels
    d[0:2, 0:2] = [[3.1, 3.2], [2.9, 9.0]]  # median 3.15 -> bin 1 (3 m)
    d[0:2, 2:4] = [[4.6, 4.6], [4.6, np.nan]]  # 3 of 4 known, median 4.6 -> bin 3 (5 m)
    d[0:2, 4:6] = [[2.0, np.nan], [np.nan, np.nan]]  # 1 of 4 known: no target
    d[2:4, 0:2] = 5.4  # within half a bin beyond the last centre -> bin 3
    d[2:4, 2:4] = 5.6  # beyond: no target
    d[2:4, 4:6] = 0.0  # 0 = unknown (sky)
    t = depth_bin_targets(d, BINS, (2, 3))
    np.testing.assert_array_equal(t, [[1, 3, -1], [3, -1, -1]])
    assert t.dtype == np.int64


def test_targets_reject_a_map_that_does_not_tile_the_feature_map():
    with pytest.raises(ValueError, match="whole multiple"):
        depth_bin_targets(np.ones((5, 6)), BINS, (2, 3))


def test_depth_ce_is_minus_log_p_of_the_true_bin_over_cells_with_targets():
    p = torch.tensor([0.1, 0.2, 0.3, 0.4]).view(1, 4, 1, 1).expand(1, 4, 1, 2).clone()
    t = torch.tensor([[[3, -1]]])
    assert float(depth_ce(p, t)) == pytest.approx(-np.log(0.4))
    t = torch.tensor([[[1, 2]]])
    assert float(depth_ce(p, t)) == pytest.approx(-(np.log(0.2) + np.log(0.3)) / 2)
    logits = torch.randn(1, 4, 1, 2, requires_grad=True)
    loss = depth_ce(torch.softmax(logits, 1), torch.tensor([[[-1, -1]]]))
    assert float(loss.detach()) == 0.0
    loss.backward()  # no target: zero loss, still differentiable


def test_depth_ce_gradient():
    logits = torch.randn(2, 5, 3, 4, dtype=torch.float64, requires_grad=True)
    t = torch.randint(-1, 5, (2, 3, 4))
    t[0, 0, 0] = 2  # at least one target
    torch.autograd.gradcheck(lambda x: depth_ce(torch.softmax(x, 1), t), (logits,))


def test_the_depth_head_fits_rendered_depth(tiny_sim_depth_root):
    """The depth cross-entropy alone, on two frames: its gradient reaches the depth head and fits it."""
    from bevfg.data import open_sequence
    from network.checkpoint import build_model
    from network.config import load_network_config
    from network.dataset import FrameStore
    from tests.conftest import TINY_NET

    torch.manual_seed(0)
    net = load_network_config("cpu", TINY_NET)
    store = FrameStore([open_sequence(tiny_sim_depth_root / "sequences" / "00")], net)
    t = store.depth_targets(0, 0)
    assert t.shape == net.feature_size
    assert (t[0] == -1).any() and (t[-1] >= 0).mean() > 0.9  # no target in the sky; the ground row has targets
    rows = np.array([[0, 0, 10]])
    img_i, img_j = store.batch(rows, None, "cpu")
    target = store.depth_batch(rows, "cpu")
    model = build_model(net, store.camera)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(25):
        est = model(img_i, img_j, return_depth=True)
        loss = depth_ce(est.depth, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert est.depth.shape == (2, net.depth_bins, *net.feature_size)
    assert losses[-1] < 0.5 * losses[0], losses


@pytest.mark.slow
def test_training_with_depth_supervision_logs_the_depth_loss(tiny_sim_depth_root, tmp_path):
    from network.train import train
    from tests.network.test_train import _cfg, _column

    cfg = _cfg(tiny_sim_depth_root, tmp_path / "run", max_steps=30, depth_weight=5.0)
    train(cfg, progress=False)
    ce = _column(tmp_path / "run", "depth_ce")
    assert len(ce) == 30 and np.isfinite(ce).all()
    assert ce[-5:].mean() < ce[:3].mean(), f"depth loss did not fall: {ce[:3].mean():.3f} -> {ce[-5:].mean():.3f}"


def test_depth_supervision_needs_depth_maps(tiny_sim_root, tmp_path):
    from bevfg.errors import ConfigError
    from network.train import train
    from tests.network.test_train import _cfg

    with pytest.raises(ConfigError, match=r"depth maps.*depth=true"):
        train(_cfg(tiny_sim_root, tmp_path / "run", max_steps=1, depth_weight=0.5), progress=False)
    bad = _cfg(tiny_sim_root, tmp_path / "run2", max_steps=1)
    with pytest.raises(ConfigError, match="depth_weight"):
        train(replace(bad, optim=replace(bad.optim, depth_weight=-1.0)), progress=False)
