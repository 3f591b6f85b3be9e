"""KITTI pose files, TUM trajectory files and KITTI ``times.txt``.

- KITTI poses: one line per frame, the first 3 rows of a 4x4 ``T_wk`` row-major
  (12 numbers). SE(2) trajectories are written lifted to the z = 0 plane.
- TUM: ``t x y z qx qy qz qw`` per line (Hamilton quaternion, scalar last), ``#``
  comments allowed.
- times.txt: one timestamp (seconds) per line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError
from bevfg.geometry import se2_to_se3, se3
from bevfg.io._text import format_row, read_numeric_rows
from bevfg.io.atomic import atomic_write_text
from bevfg.types import Trajectory


def _check_rotation(path: Path, lineno: int, R: np.ndarray, tol: float = 1e-3) -> None:
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > tol or np.linalg.det(R) < 0:
        raise InputFileError(path, f"rotation part is not a rotation (|R^T R - I| = {err:.2g})", lineno)


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI pose file -> (N, 4, 4) float64 ``T_wk``."""
    rows = read_numeric_rows(path, 12, "KITTI pose")
    if not rows:
        raise InputFileError(path, "no poses in file")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    for k, (lineno, values) in enumerate(rows):
        poses[k, :3, :] = values.reshape(3, 4)
        _check_rotation(Path(path), lineno, poses[k, :3, :3])
    return poses


def _as_se3(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((3, 3), (4, 4)):
        raise ValueError(f"poses must be (N, 3, 3) or (N, 4, 4), got {poses.shape}")
    return se2_to_se3(poses) if poses.shape[-1] == 3 else poses


def write_kitti_poses(path: str | Path, poses: np.ndarray) -> Path:
    """Write (N, 4, 4) SE(3) or (N, 3, 3) SE(2) poses as a KITTI pose file (atomic)."""
    T = _as_se3(poses)
    text = "".join(format_row(p[:3, :].reshape(-1)) + "\n" for p in T)
    return atomic_write_text(path, text)


def _quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (qx, qy, qz, qw) -> (N, 3, 3) rotations (normalised first)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _rot_to_quat(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N, 4) unit quaternions (qx, qy, qz, qw), qw >= 0."""
    out = np.empty((len(R), 4))
    for k, M in enumerate(R):
        tr = np.trace(M)
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            w, x, y, z = s / 4, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s
        else:
            i = int(np.argmax(np.diag(M)))
            j, k2 = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(max(1.0 + M[i, i] - M[j, j] - M[k2, k2], 1e-300))
            v = np.empty(3)
            v[i] = s / 4
            v[j] = (M[j, i] + M[i, j]) / s
            v[k2] = (M[k2, i] + M[i, k2]) / s
            w = (M[k2, j] - M[j, k2]) / s
            x, y, z = v
        q = np.array([x, y, z, w])
        out[k] = q if w >= 0 else -q
    return out


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file -> Trajectory with (N, 4, 4) poses."""
    rows = read_numeric_rows(path, 8, "TUM")
    if not rows:
        raise InputFileError(path, "no poses in file")
    data = np.stack([v for _, v in rows])
    for lineno, v in rows:
        n = np.linalg.norm(v[4:])
        if abs(n - 1.0) > 1e-2:
            raise InputFileError(path, f"quaternion norm {n:.4g} is not 1", lineno)
    stamps = data[:, 0]
    bad = np.nonzero(np.diff(stamps) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", rows[bad[0] + 1][0])
    return Trajectory(stamps, se3(_quat_to_rot(data[:, 4:]), data[:, 1:4]))


def write_tum(path: str | Path, traj: Trajectory) -> Path:
    """Write a Trajectory (SE(2) or SE(3)) as a TUM file (atomic)."""
    T = _as_se3(traj.poses)
    q = _rot_to_quat(T[:, :3, :3])
    lines = ["# timestamp x y z qx qy qz qw\n"]
    for t, p, qk in zip(traj.stamps, T, q, strict=True):
        lines.append(format_row(np.concatenate([[t], p[:3, 3], qk])) + "\n")
    return atomic_write_text(path, "".join(lines))


def read_times(path: str | Path) -> np.ndarray:
    """Read a KITTI ``times.txt`` -> (N,) seconds, checked strictly increasing."""
    rows = read_numeric_rows(path, 1, "times")
    if not rows:
        raise InputFileError(path, "no timestamps in file")
    t = np.array([v[0] for _, v in rows])
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", rows[bad[0] + 1][0])
    return t


def write_times(path: str | Path, stamps: np.ndarray) -> Path:
    """Write timestamps (N,) one per line (atomic)."""
    return atomic_write_text(path, "".join(f"{float(t)!r}\n" for t in np.asarray(stamps).reshape(-1)))


def read_trajectory(path: str | Path, times: str | Path | None = None) -> Trajectory:
    """Read a KITTI or TUM trajectory file, telling them apart by the column count.

    KITTI files carry no timestamps: they come from ``times`` when given, else the
    frame index is used as the stamp.
    """
    path = Path(path)
    rows = read_numeric_rows(path, (8, 12), "trajectory")
    if not rows:
        raise InputFileError(path, "no poses in file")
    if len(rows[0][1]) == 8:
        return read_tum(path)
    poses = read_kitti_poses(path)
    stamps = read_times(times) if times is not None else np.arange(len(poses), dtype=np.float64)
    if len(stamps) != len(poses):
        raise InputFileError(path, f"{len(poses)} poses but {len(stamps)} timestamps in {times}")
    return Trajectory(stamps, poses)
