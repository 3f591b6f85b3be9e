"""Pair targets from a trajectory other than the ground truth (self-supervised fine-tuning).

A :class:`TrajectoryLabels` holds one sequence's per-frame SE(2) body poses, dead-reckoned
from its own speed and yaw-rate logs or chained from a geometric front end's steps, and a
confidence weight per frame step. A training pair (i, j) takes its target ``T_ij`` from those
poses and its weight from the steps between its frames: the smallest of them, so a pair that
spans one unreliable step (a gap in the log, a failed geometric step) is as unreliable as that
step. Pairs of weight 0 are dropped from the pair pools and never sampled.

:func:`network.train.train` takes them as :class:`PseudoTargets` in place of the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from network.pairs import PairPools

__all__ = ["PseudoTargets", "TrajectoryLabels"]


@dataclass(frozen=True)
class TrajectoryLabels:
    """One sequence's pseudo trajectory and its per-step confidence.

    Attributes:
        poses: (N, 3, 3) SE(2) body poses ``T_w_bk`` of the sequence's N frames (frame 0: any
            pose; only relative poses are used).
        step_weight: (N - 1,) weight in [0, 1] of the step from frame k to k + 1.
        source: what the poses came from ("speed", "geometric"), for the record.
    """

    poses: np.ndarray
    step_weight: np.ndarray
    source: str = ""

    def __post_init__(self):
        poses, w = np.asarray(self.poses, dtype=np.float64), np.asarray(self.step_weight, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (3, 3) or len(poses) < 2:
            raise ValueError(f"poses must be (N >= 2, 3, 3), got {poses.shape}")
        if w.shape != (len(poses) - 1,):
            raise ValueError(f"step_weight must be (N - 1,) = ({len(poses) - 1},), got {w.shape}")
        if not np.isfinite(poses).all():
            raise ValueError("poses must be finite (give a failed step any pose and weight 0)")
        if not (np.isfinite(w).all() and (w >= 0).all() and (w <= 1).all()):
            raise ValueError("step_weight must lie in [0, 1]")
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "step_weight", w)

    def __len__(self) -> int:
        return len(self.poses)

    def pair_weights(self, pairs: np.ndarray) -> np.ndarray:
        """Weights (P,) of pairs (P, 2) (i, j), either order: the smallest step weight between i and j.

        A pair of one frame with itself (i = j) has weight 1.
        """
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        lo, hi = pairs.min(axis=1), pairs.max(axis=1)
        # Sparse-table-free: pairs span at most a few tens of frames, a loop over the gap is cheap.
        out = np.ones(len(pairs))
        for gap in np.unique(hi - lo):
            if gap == 0:
                continue
            sel = np.nonzero(hi - lo == gap)[0]
            idx = lo[sel, None] + np.arange(gap)[None, :]  # (S, gap) steps lo .. hi - 1
            out[sel] = self.step_weight[idx].min(axis=1)
        return out

    def restrict(self, pools: PairPools) -> PairPools:
        """``pools`` without the pairs of weight 0."""

        def keep(p: np.ndarray) -> np.ndarray:
            return p[self.pair_weights(p) > 0] if len(p) else p

        return PairPools(keep(pools.translation), keep(pools.rotation), keep(pools.static))


@dataclass(frozen=True)
class PseudoTargets:
    """What a training run takes in place of the ground truth.

    Attributes:
        labels: sequence directory (``str(Sequence.root)``) -> its :class:`TrajectoryLabels`.
        attitude_source: where a levelled network's per-frame pitch and roll come from
            (``network.dataset.ATTITUDE_SOURCES``: "imu" integrates the sequence's own gyro;
            "true" would read the ground truth).
    """

    labels: dict = field(default_factory=dict)
    attitude_source: str = "imu"

    def of(self, seq) -> TrajectoryLabels:
        """The labels of sequence ``seq`` (checked against its frame count)."""
        lab = self.labels.get(str(seq.root))
        if lab is None:
            raise KeyError(f"{seq.root}: no pseudo-labels (have: {', '.join(self.labels) or 'none'})")
        if len(lab) != len(seq):
            raise ValueError(f"{seq.root}: {len(seq)} frames but pseudo-labels for {len(lab)}")
        return lab
