"""Real-clip validation inside training (network.realval) and weighted sequence sampling (network.pairs)."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest
import torch

from bevfg.geometry import se2
from network.pairs import PairConfig, PairPools, sample_epoch
from network.realval import clip_frames, gap_pairs, score_pairs
from tests.network.test_train import _cfg


def test_clip_frames_grid_and_evenly_spread_runs():
    np.testing.assert_array_equal(clip_frames(20, (3, 6, 9), 0), np.arange(0, 20, 3))
    np.testing.assert_array_equal(clip_frames(20, (4, 6), 100), np.arange(0, 20, 2))  # gcd 2
    f = clip_frames(160, (3, 6, 9), 8)  # two runs of 4 grid frames: the first and the last (159 is on the grid)
    np.testing.assert_array_equal(f, [0, 3, 6, 9, 150, 153, 156, 159])
    pairs = {g: gap_pairs(f, g) for g in (3, 6, 9)}
    assert [len(pairs[g]) for g in (3, 6, 9)] == [6, 4, 2]  # no pair across the two runs
    np.testing.assert_array_equal(f[pairs[9]], [[0, 9], [150, 159]])


def test_score_pairs_hand_case():
    gt = np.stack([se2(1.0, 0.0, 0.0), se2(2.0, 0.0, 0.1), se2(0.0, 0.0, 0.2)])  # the last one turns in place
    est = np.stack([se2(0.5, 0.0, 0.0), se2(1.0, 0.0, 0.1), se2(0.0, 0.3, 0.0)])
    s = score_pairs(est, gt)
    assert s["pairs"] == 3 and s["true_fwd_m"] == pytest.approx(1.0)
    assert s["scale_ratio"] == pytest.approx(1.5 / 3.0)
    assert s["step_err_pct"] == pytest.approx(100 * 1.5 / 3.0)  # the turn in place does not count
    assert s["yaw_err_deg"] == pytest.approx(np.rad2deg(0.2) / 3)


def _pools(n_trans: int, n_rot: int) -> PairPools:
    t = np.stack([np.arange(n_trans), np.arange(n_trans) + 1], 1)
    r = np.stack([np.arange(n_rot), np.arange(n_rot) + 2], 1)
    return PairPools(t.astype(np.int64), r.astype(np.int64), np.zeros((0, 2), np.int64))


def test_weighted_sampling_follows_the_weights_not_the_pool_sizes():
    pools, cfg = [_pools(1000, 100), _pools(10, 0), _pools(5, 5)], PairConfig(rot_prob=0.5)
    a = sample_epoch(pools, 4000, cfg, 3, 0, weights=[0.2, 0.8, 0.0])
    share = np.bincount(a[:, 0], minlength=3) / len(a)
    assert share[2] == 0 and share[1] == pytest.approx(0.8, abs=0.03)
    assert (a[a[:, 0] == 1][:, 2] - a[a[:, 0] == 1][:, 1] == 1).all()  # no rotation pool: translation pairs
    np.testing.assert_array_equal(a, sample_epoch(pools, 4000, cfg, 3, 0, weights=[0.2, 0.8, 0.0]))
    plain = sample_epoch(pools, 4000, cfg, 3, 0)  # unweighted: the pool sizes rule
    assert np.mean(plain[:, 0] == 0) > 0.9
    with pytest.raises(ValueError, match="3 finite values"):
        sample_epoch(pools, 10, cfg, 3, 0, weights=[1.0, 1.0])


@pytest.mark.slow
def test_training_scores_real_clips_at_their_own_camera(tiny_sim_root, tmp_path):
    """A run with real_val writes one real_val.csv row per clip and gap; the rows equal the trained model's
    own estimates on those pairs (the clip's copy is the same network), scored by hand."""
    from bevfg.data import open_sequence
    from network.checkpoint import load_checkpoint, model_from_checkpoint
    from network.dataset import FrameStore
    from network.pairs import pair_targets
    from network.train import train

    seq_dir = tiny_sim_root / "sequences" / "00"
    cfg = _cfg(tiny_sim_root, tmp_path / "run", max_steps=2)
    data = replace(cfg.data, real_val=(str(seq_dir),), real_val_gaps=(2, 4), real_val_frames=9, weights=(1.0,))
    final = train(replace(cfg, data=data), progress=False)
    with open(tmp_path / "run" / "real_val.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["clip"], r["gap"]) for r in rows] == [("00", "2"), ("00", "4")]
    assert load_checkpoint(final)["metrics"]["real_00_g2_scale_ratio"] == pytest.approx(float(rows[0]["scale_ratio"]))
    model, _ = model_from_checkpoint(final)
    seq = open_sequence(seq_dir)
    frames = clip_frames(len(seq), (2, 4), 9)
    store = FrameStore([seq], model.cfg, camera=model.camera)
    for r, gap in zip(rows, (2, 4), strict=True):
        idx = gap_pairs(frames, gap)
        pairs = np.column_stack([np.zeros(len(idx), np.int64), frames[idx]])
        with torch.no_grad():
            est = model(*store.batch(pairs, augment_seed=None, device="cpu")).T_ij.double().numpy()
        want = score_pairs(est, pair_targets(seq.gt_se2, frames[idx]))
        assert int(r["pairs"]) == want["pairs"] == len(idx)
        for k in ("scale_ratio", "step_err_pct", "yaw_err_deg"):
            assert float(r[k]) == pytest.approx(want[k], rel=1e-4, abs=1e-6), k
