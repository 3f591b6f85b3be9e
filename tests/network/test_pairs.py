"""Pair sampling: pools respect their ranges, epochs are reproducible, the rotation share holds."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import path_length, se2, se2_xyt
from network.pairs import PairConfig, build_pools, pair_targets, sample_epoch


def _path(n=200):
    # 0.5 m per frame straight, then a left turn of 90 deg over 20 frames, then a stop.
    x, y, th = [0.0], [0.0], [0.0]
    for k in range(1, n):
        step = 0.0 if k > n - 20 else 0.5
        dth = np.pi / 2 / 20 if 80 <= k < 100 else 0.0
        th.append(th[-1] + dth)
        x.append(x[-1] + step * np.cos(th[-1]))
        y.append(y[-1] + step * np.sin(th[-1]))
    return se2(np.array(x), np.array(y), np.array(th))


def test_pools_respect_ranges():
    T = _path()
    cfg = PairConfig(min_m=1.5, max_m=4.0, rot_min_deg=8.0, rot_max_m=6.0)
    pools = build_pools(T, cfg)
    d = path_length(T)
    travel = d[pools.translation[:, 1]] - d[pools.translation[:, 0]]
    assert len(pools.translation) > 100
    assert travel.min() >= 1.5 - 1e-9 and travel.max() <= 4.0 + 1e-9
    yaw = se2_xyt(T)[:, 2]
    dyaw = np.abs(yaw[pools.rotation[:, 1]] - yaw[pools.rotation[:, 0]])
    assert len(pools.rotation) > 0 and np.rad2deg(dyaw).min() >= 8.0 - 1e-9
    assert np.all(pools.rotation[:, 0] >= 65) and np.all(pools.rotation[:, 1] <= 112)  # only around the turn
    assert len(pools.static) > 0 and np.all(pools.static[:, 0] >= 180)
    assert np.all(pools.translation[:, 0] < pools.translation[:, 1])


def test_epochs_reproducible_and_distinct():
    pools = [build_pools(_path(), PairConfig()), build_pools(_path(120), PairConfig())]
    cfg = PairConfig()
    a = sample_epoch(pools, 500, cfg, seed=3, epoch=0)
    np.testing.assert_array_equal(a, sample_epoch(pools, 500, cfg, seed=3, epoch=0))
    assert not np.array_equal(a, sample_epoch(pools, 500, cfg, seed=3, epoch=1))
    assert not np.array_equal(a, sample_epoch(pools, 500, cfg, seed=4, epoch=0))
    assert set(np.unique(a[:, 0])) == {0, 1}


@pytest.mark.parametrize("rot_prob", [0.0, 0.5, 0.7])
def test_rotation_share(rot_prob):
    T = _path()
    cfg = PairConfig(rot_prob=rot_prob, static_prob=0.0)
    pools = [build_pools(T, cfg)]
    rows = sample_epoch(pools, 4000, cfg, seed=0, epoch=0)
    rot = {tuple(p) for p in pools[0].rotation}
    share = np.mean([(i, j) in rot for _, i, j in rows])
    # Translation-pool pairs inside the turn can also be rotation pairs: the share is at least rot_prob.
    assert share >= rot_prob - 0.03
    if rot_prob == 0.0:
        assert share < 0.2


def test_reverse_and_targets():
    T = _path()
    cfg = PairConfig(reverse_prob=1.0)
    rows = sample_epoch([build_pools(T, cfg)], 50, cfg, seed=0, epoch=0)
    assert np.all(rows[:, 1] >= rows[:, 2])
    tgt = pair_targets(T, rows[:, 1:])
    fwd = rows[(rows[:, 1] < 60)]
    assert len(fwd) == 0 or np.all(pair_targets(T, fwd[:, 1:])[:, 0, 2] <= 0)  # backward motion: negative x
    assert tgt.shape == (50, 3, 3)


def test_bad_config_and_empty_pools():
    with pytest.raises(ValueError, match="min_m"):
        PairConfig(min_m=5.0, max_m=1.0)
    static = se2(np.zeros(10), np.zeros(10), np.zeros(10))
    with pytest.raises(ValueError, match="no training pairs"):
        sample_epoch([build_pools(static, PairConfig(include_static=False))], 5, PairConfig(), 0, 0)
