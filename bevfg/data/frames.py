"""Pose frames the NCLT and RobotCar readers share: forward-right-down (FRD) datasets in our
forward-left-up (FLU) body axes, and ground truth sampled at the frames.

NCLT's body and worlds, RobotCar's vehicle and its INS (NED) are x forward, y right,
z down; ours are x forward, y left, z up. Euler angles are ``Rz(yaw) Ry(pitch) Rx(roll)``
(:func:`bevfg.geometry.euler_zyx`).
"""

from __future__ import annotations

import numpy as np

from bevfg.data.base import associate_nearest, rebase_poses
from bevfg.data.files import note
from bevfg.geometry import euler_zyx

__all__ = ["R_FLU_FRD", "T_frd_flu", "frd_to_flu", "note_missing_gt", "poses_at_frames", "xyzrpy_to_se3"]

#: Axes of a forward-right-down frame (NCLT body, Oxford vehicle, NED) in our forward-left-up.
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def xyzrpy_to_se3(xyzrpy: np.ndarray, degrees: bool = False) -> np.ndarray:
    """(..., 6) (x, y, z, roll, pitch, yaw) -> (..., 4, 4) with :func:`euler_zyx` rotation."""
    v = np.asarray(xyzrpy, dtype=np.float64)
    if v.shape[-1] != 6:
        raise ValueError(f"expected 6 values (x, y, z, roll, pitch, yaw), got {v.shape[-1]}")
    ang = np.deg2rad(v[..., 3:]) if degrees else v[..., 3:]
    T = np.zeros((*v.shape[:-1], 4, 4))
    T[..., :3, :3] = euler_zyx(ang[..., 0], ang[..., 1], ang[..., 2])
    T[..., :3, 3] = v[..., :3]
    T[..., 3, 3] = 1.0
    return T


def frd_to_flu(T_frd: np.ndarray, height: float = 0.0) -> np.ndarray:
    """Poses of a forward-right-down body in a forward-right-down world (NED-like) -> poses
    of our body (forward-left-up, origin ``height`` metres below) in a forward-left-up world.

    ``F @ T @ T_frd_flu(height)`` with F = diag(1, -1, -1, 1): a yaw to the right (positive
    about z down) becomes a negative yaw about z up; y (right) becomes -y (left).
    """
    F = np.eye(4)
    F[:3, :3] = R_FLU_FRD
    return F @ np.asarray(T_frd, dtype=np.float64) @ T_frd_flu(height)


def T_frd_flu(height: float = 0.0) -> np.ndarray:
    """T_src_body (4, 4): our body frame (x fwd, y left, z up, origin ``height`` metres below
    the source frame's origin) seen from a forward-right-down source frame."""
    T = np.eye(4)
    T[:3, :3] = R_FLU_FRD
    T[2, 3] = height  # z down: the body origin lies below
    return T


def poses_at_frames(
    stamps: np.ndarray, t_ref: np.ndarray, T_ref: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth at each frame: the nearest reference pose within ``tolerance``.

    Args:
        stamps: (N,) frame times, seconds.
        t_ref: (M,) sorted reference times, seconds.
        T_ref: (M, 4, 4) reference body poses.
        tolerance: largest accepted |t_frame - t_ref|, seconds.
    Returns:
        gt: (N, 4, 4) poses re-based at the first frame with a reference pose (NaN elsewhere).
        valid: (N,) bool, which frames have one.
    """
    idx, valid = associate_nearest(stamps, t_ref, tolerance)
    T = np.full((len(stamps), 4, 4), np.nan)
    T[valid] = T_ref[idx[valid]]
    return rebase_poses(T, valid), valid


def note_missing_gt(notes: list[str], where: object, valid: np.ndarray, tolerance: float) -> None:
    """Record (without a warning) how many frames have no ground truth within ``tolerance`` s."""
    if not valid.all():
        note(
            notes,
            f"{where}: {int((~valid).sum())} of {len(valid)} frames have no ground truth within {tolerance} s",
            warn=False,
        )
