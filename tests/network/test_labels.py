"""Pseudo-label pair weights and the weighted pose loss: hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevfg.geometry import se2
from network.labels import PseudoTargets, TrajectoryLabels
from network.losses import pose_loss
from network.pairs import PairConfig, PairPools, build_pools, sample_epoch


def _straight(n: int, step: float = 1.0) -> np.ndarray:
    return np.stack([se2(step * k, 0.0, 0.0) for k in range(n)])


def test_pair_weight_is_the_smallest_step_weight_between_the_frames():
    lab = TrajectoryLabels(_straight(6), np.array([1.0, 0.5, 0.0, 0.8, 1.0]))
    pairs = np.array([[0, 1], [0, 2], [1, 2], [3, 5], [5, 3], [1, 4], [2, 2]])
    np.testing.assert_allclose(lab.pair_weights(pairs), [1.0, 0.5, 0.5, 0.8, 0.8, 0.0, 1.0])


def test_pairs_of_weight_zero_are_never_sampled():
    w = np.ones(39)
    w[10] = 0.0  # one step of the log not covered: every pair across frames 10 -> 11 is dropped
    lab = TrajectoryLabels(_straight(40, 0.5), w)
    cfg = PairConfig(min_m=0.5, max_m=4.0, max_gap=10, rot_prob=0.0, static_prob=0.0)
    pools = lab.restrict(build_pools(lab.poses, cfg))
    full = build_pools(lab.poses, cfg)
    assert 0 < len(pools.translation) < len(full.translation)
    drawn = sample_epoch([pools], 500, cfg, seed=3, epoch=0)
    across = (np.minimum(drawn[:, 1], drawn[:, 2]) <= 10) & (np.maximum(drawn[:, 1], drawn[:, 2]) >= 11)
    assert not across.any()
    assert (lab.pair_weights(drawn[:, 1:]) > 0).all()


@pytest.mark.parametrize(
    "poses, weights, why",
    [
        (np.zeros((1, 3, 3)), np.zeros(0), "one frame"),
        (_straight(3), np.ones(3), "N weights"),
        (_straight(3), np.array([1.0, 1.5]), "weight > 1"),
        (np.full((3, 3, 3), np.nan), np.ones(2), "NaN poses"),
    ],
)
def test_bad_labels_are_refused(poses, weights, why):
    with pytest.raises(ValueError):
        TrajectoryLabels(poses, weights)


def test_pseudo_targets_check_the_frame_count():
    class Seq:
        root = "/x/seq"

        def __len__(self):
            return 5

    targets = PseudoTargets({"/x/seq": TrajectoryLabels(_straight(4), np.ones(3))})
    with pytest.raises(ValueError, match="5 frames but pseudo-labels for 4"):
        targets.of(Seq())


def test_weighted_pose_loss_is_the_weighted_mean():
    gt = torch.tensor(np.stack([se2(1.0, 0.0, 0.0), se2(2.0, 0.0, 0.0)]), dtype=torch.float32)
    pred = torch.tensor(np.stack([se2(1.5, 0.0, 0.0), se2(2.0, 1.0, 0.1)]), dtype=torch.float32)
    # per pair: 0.5 and 1.0 + 10 * 0.1 = 2.0
    plain, _ = pose_loss(pred, gt)
    assert float(plain) == pytest.approx(1.25, abs=1e-5)
    only_first, parts = pose_loss(pred, gt, weight=torch.tensor([1.0, 0.0]))
    assert float(only_first) == pytest.approx(0.5, abs=1e-5) and float(parts["ty"]) == pytest.approx(0.0)
    weighted, _ = pose_loss(pred, gt, weight=torch.tensor([0.25, 0.75]))
    assert float(weighted) == pytest.approx(0.25 * 0.5 + 0.75 * 2.0, abs=1e-5)
    same, _ = pose_loss(pred, gt, weight=torch.tensor([3.0, 3.0]))
    assert float(same) == pytest.approx(float(plain), abs=1e-6)
    with pytest.raises(ValueError, match="weight must be"):
        pose_loss(pred, gt, weight=torch.ones(3))


def test_restrict_keeps_empty_pools_empty():
    lab = TrajectoryLabels(_straight(3), np.zeros(2))
    empty = np.zeros((0, 2), np.int64)
    out = lab.restrict(PairPools(np.array([[0, 2]]), empty, empty))
    assert out.translation.shape == (0, 2) and out.rotation.shape == (0, 2)
