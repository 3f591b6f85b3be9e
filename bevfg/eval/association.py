"""Pairing estimate poses with ground-truth poses, by index, by frame index or by timestamp."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from bevfg.eval._checks import EvalError, as_poses
from bevfg.types import Trajectory


class Association(str, Enum):
    """How estimate poses are paired with ground-truth poses."""

    INDEX = "index"  #: pose k with pose k; lengths must be equal
    FRAME = "frame"  #: the estimate's frame_ids with the ground-truth poses of the same frame ids
    TIME = "time"  #: nearest ground-truth stamp within a tolerance, one-to-one

    @classmethod
    def parse(cls, value: Association | str) -> Association:
        try:
            return cls(value.value if isinstance(value, Association) else str(value).lower())
        except ValueError:
            raise EvalError(f"unknown association {value!r}; choose from {[m.value for m in cls]}") from None


@dataclass(frozen=True)
class AssociationResult:
    """Matched pairs: ``gt.poses[k]`` belongs with ``est.poses[k]``.

    Attributes:
        gt, est: (M,) associated sub-trajectories, same length.
        gt_index, est_index: (M,) indices into the input trajectories.
        method: the association used.
        max_dt: largest |t_est - t_gt| over the pairs, seconds (0 for index association).
        n_gt, n_est: sizes of the inputs.
    """

    gt: Trajectory = field(repr=False)
    est: Trajectory = field(repr=False)
    gt_index: np.ndarray = field(repr=False)
    est_index: np.ndarray = field(repr=False)
    method: Association
    max_dt: float
    n_gt: int
    n_est: int

    @property
    def n_matched(self) -> int:
        return len(self.gt_index)


def _as_traj(x: Trajectory | np.ndarray, name: str) -> Trajectory:
    if isinstance(x, Trajectory):
        as_poses(x, name)
        return x
    as_poses(x, name)
    poses = np.asarray(x, dtype=np.float64)
    return Trajectory(np.arange(len(poses), dtype=np.float64), poses)


def associate(
    gt: Trajectory | np.ndarray,
    est: Trajectory | np.ndarray,
    *,
    by: Association | str = Association.INDEX,
    tol: float = 0.01,
    offset: float = 0.0,
) -> AssociationResult:
    """Pair the poses of ``est`` with those of ``gt``.

    Args:
        gt, est: trajectories (or bare (N, d+1, d+1) pose arrays, index association only).
        by: ``"index"`` (equal lengths required), ``"frame"`` (estimate pose k with the
            ground-truth pose whose ``frame_ids`` entry equals the estimate's: a strided or
            partial run against a full ground-truth file) or ``"time"``: every estimate stamp
            ``t + offset`` is paired with the nearest ground-truth stamp if it lies within
            ``tol`` seconds; each ground-truth pose is used at most once (the closer
            estimate wins).
        tol: time tolerance, seconds.
        offset: added to the estimate's stamps before matching, seconds.
    Raises:
        EvalError: mismatched lengths (index), estimate frames without ground truth (frame),
            non-overlapping stamps or fewer than 2 matches (time), non-finite poses or stamps.
    """
    method = Association.parse(by)
    gt_t, est_t = _as_traj(gt, "ground truth"), _as_traj(est, "estimate")
    n_gt, n_est = len(gt_t), len(est_t)
    if method is Association.INDEX:
        if n_gt != n_est:
            raise EvalError(
                f"mismatched lengths: ground truth has {n_gt} poses, the estimate {n_est}; "
                "index association needs equal lengths (associate by time with timestamps instead)"
            )
        idx = np.arange(n_gt)
        return AssociationResult(gt_t, est_t, idx, idx.copy(), method, 0.0, n_gt, n_est)
    if method is Association.FRAME:
        gt_idx = _frame_index(gt_t.frame_ids, est_t.frame_ids)
        est_idx = np.arange(n_est)
        return AssociationResult(gt_t.select(gt_idx), est_t, gt_idx, est_idx, method, 0.0, n_gt, n_est)

    for name, t in (("ground truth", gt_t.stamps), ("estimate", est_t.stamps)):
        if not np.isfinite(t).all():
            raise EvalError(f"{name}: timestamp {int(np.argmin(np.isfinite(t)))} is not finite")
        if np.any(np.diff(t) <= 0):
            raise EvalError(f"{name}: timestamps are not strictly increasing")
    if tol < 0:
        raise EvalError(f"time tolerance must be >= 0, got {tol}")
    t_gt, t_est = gt_t.stamps, est_t.stamps + offset
    est_idx, gt_idx, dt = _nearest_one_to_one(t_gt, t_est, tol)
    if len(est_idx) < 2:
        raise EvalError(
            f"timestamps do not overlap: ground truth spans [{t_gt[0]:.6f}, {t_gt[-1]:.6f}] s, "
            f"the estimate [{t_est[0]:.6f}, {t_est[-1]:.6f}] s (offset {offset} s); "
            f"{len(est_idx)} pairs within {tol} s, at least 2 needed"
        )
    return AssociationResult(
        gt_t.select(gt_idx), est_t.select(est_idx), gt_idx, est_idx, method, float(dt.max()), n_gt, n_est
    )


def _frame_index(gt_ids: np.ndarray, est_ids: np.ndarray) -> np.ndarray:
    """Indices (K,) into ``gt_ids`` (N,) of each of ``est_ids`` (K,); every estimate frame must
    have ground truth and appear once."""
    if len(np.unique(est_ids)) != len(est_ids):
        raise EvalError("estimate: frame ids repeat; frame association needs each frame once")
    order = np.argsort(gt_ids, kind="stable")
    pos = np.clip(np.searchsorted(gt_ids[order], est_ids), 0, len(gt_ids) - 1)
    found = gt_ids[order][pos] == est_ids
    if not found.all():
        missing = est_ids[~found]
        raise EvalError(
            f"{len(missing)} of {len(est_ids)} estimate frames have no ground truth (first: frame {missing[0]}; "
            f"ground-truth frames {gt_ids.min()}..{gt_ids.max()})"
        )
    return order[pos]


def _nearest_one_to_one(t_gt: np.ndarray, t_est: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (est_idx, gt_idx, |dt|), each (M,), in estimate order: every estimate stamp with
    its nearest ground-truth stamp within ``tol``, each ground-truth stamp used at most once
    (the closer estimate wins).

    Args:
        t_gt: (N,) strictly increasing ground-truth stamps, seconds.
        t_est: (K,) strictly increasing estimate stamps, seconds (offset applied).
    """
    n_gt = len(t_gt)
    # Nearest ground-truth stamp of every estimate stamp: the neighbours either side.
    right = np.clip(np.searchsorted(t_gt, t_est), 0, n_gt - 1)
    left = np.clip(right - 1, 0, n_gt - 1)
    pick_left = np.abs(t_est - t_gt[left]) <= np.abs(t_est - t_gt[right])
    nearest = np.where(pick_left, left, right)
    dt = np.abs(t_est - t_gt[nearest])
    ok = dt <= tol
    est_idx, gt_idx, dt = np.nonzero(ok)[0], nearest[ok], dt[ok]
    # One-to-one: where several estimates hit the same ground-truth pose keep the closest.
    order = np.lexsort((dt, gt_idx))
    first = np.ones(len(order), dtype=bool)
    first[1:] = gt_idx[order][1:] != gt_idx[order][:-1]
    keep = np.sort(order[first])
    return est_idx[keep], gt_idx[keep], dt[keep]
