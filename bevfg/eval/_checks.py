"""Shared by the metrics: one error type, input checks whose messages name the bad value,
and the cumulative path length."""

from __future__ import annotations

import numpy as np

from bevfg.errors import BevfgError
from bevfg.geometry import se2_to_se3
from bevfg.types import Trajectory


class EvalError(BevfgError, ValueError):
    """Trajectories cannot be evaluated as given (mismatched, non-finite, too short, no overlap)."""


def as_poses(traj: Trajectory | np.ndarray, name: str) -> np.ndarray:
    """Poses of a Trajectory or array as (N, 4, 4) float64 SE(3); SE(2) is lifted to z = 0.

    Raises:
        EvalError: wrong shape, or a non-finite pose (the message names its index).
    """
    poses = traj.poses if isinstance(traj, Trajectory) else np.asarray(traj, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((3, 3), (4, 4)):
        raise EvalError(f"{name}: poses must be (N, 3, 3) SE(2) or (N, 4, 4) SE(3), got shape {poses.shape}")
    if len(poses) == 0:
        raise EvalError(f"{name}: no poses")
    finite = np.isfinite(poses).all(axis=(1, 2))
    if not finite.all():
        k = int(np.argmin(finite))
        raise EvalError(f"{name}: pose {k} is not finite (NaN or inf); {int((~finite).sum())} bad poses in all")
    return se2_to_se3(poses) if poses.shape[-1] == 3 else poses.astype(np.float64, copy=False)


def as_pair(gt, est) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) SE(3) poses of an associated pair; equal lengths required."""
    P_gt, P_est = as_poses(gt, "ground truth"), as_poses(est, "estimate")
    if len(P_gt) != len(P_est):
        raise EvalError(
            f"mismatched lengths: ground truth has {len(P_gt)} poses, the estimate {len(P_est)}; "
            "associate them first (bevfg.eval.associate, by index or by time)"
        )
    return P_gt, P_est


def is_se2(traj: Trajectory | np.ndarray) -> bool:
    poses = traj.poses if isinstance(traj, Trajectory) else np.asarray(traj)
    return poses.shape[-1] == 3


def path_dist(positions: np.ndarray) -> np.ndarray:
    """Cumulative path length (N,) of positions (N, d), as the devkit's trajectoryDistances."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(steps)])
