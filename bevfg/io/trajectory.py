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
from bevfg.io._text import NumericTable, format_row, read_numeric_table
from bevfg.io.atomic import atomic_write_text
from bevfg.types import Trajectory


def _check_rotations(table: NumericTable, R: np.ndarray, tol: float = 1e-3) -> None:
    """Raise naming the first line whose rotation (of R (N, 3, 3)) is not one: |R R^T - I| > tol
    or a reflection (det < 0). Row by row dot products: (N, 3) vector operations throughout."""
    r0, r1, r2 = R[:, 0], R[:, 1], R[:, 2]  # (N, 3) rows

    def dot(u, v):
        return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]

    gram = (dot(r0, r0) - 1.0, dot(r1, r1) - 1.0, dot(r2, r2) - 1.0, dot(r0, r1), dot(r0, r2), dot(r1, r2))
    err = np.max(np.abs(np.stack(gram)), axis=0)  # |R R^T - I|, largest entry
    det = (
        r0[:, 0] * (r1[:, 1] * r2[:, 2] - r1[:, 2] * r2[:, 1])
        - r0[:, 1] * (r1[:, 0] * r2[:, 2] - r1[:, 2] * r2[:, 0])
        + r0[:, 2] * (r1[:, 0] * r2[:, 1] - r1[:, 1] * r2[:, 0])
    )
    bad = np.nonzero((err > tol) | (det < 0))[0]
    if len(bad):
        k = int(bad[0])
        msg = f"rotation part is not a rotation (|R^T R - I| = {err[k]:.2g})"
        raise InputFileError(table.path, msg, table.lineno(k))


def _kitti_poses(table: NumericTable) -> np.ndarray:
    """(N, 4, 4) poses of parsed KITTI rows (N, 12), rotations checked."""
    if len(table.values) == 0:
        raise InputFileError(table.path, "no poses in file")
    poses = np.tile(np.eye(4), (len(table.values), 1, 1))
    poses[:, :3, :] = table.values.reshape(-1, 3, 4)
    _check_rotations(table, poses[:, :3, :3])
    return poses


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI pose file -> (N, 4, 4) float64 ``T_wk``."""
    return _kitti_poses(read_numeric_table(path, 12, "KITTI pose"))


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


def _tum(table: NumericTable) -> Trajectory:
    """Trajectory of parsed TUM rows (N, 8): unit quaternions, increasing stamps checked."""
    path, data = table.path, table.values
    if len(data) == 0:
        raise InputFileError(path, "no poses in file")
    norm = np.linalg.norm(data[:, 4:], axis=1)
    bad = np.nonzero(np.abs(norm - 1.0) > 1e-2)[0]
    if len(bad):
        raise InputFileError(path, f"quaternion norm {norm[bad[0]]:.4g} is not 1", table.lineno(int(bad[0])))
    stamps = data[:, 0]
    bad = np.nonzero(np.diff(stamps) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", table.lineno(int(bad[0]) + 1))
    return Trajectory(stamps, se3(_quat_to_rot(data[:, 4:]), data[:, 1:4]))


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file -> Trajectory with (N, 4, 4) poses."""
    return _tum(read_numeric_table(path, 8, "TUM"))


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
    table = read_numeric_table(path, 1, "times")
    if len(table.values) == 0:
        raise InputFileError(path, "no timestamps in file")
    t = table.values[:, 0]
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", table.lineno(int(bad[0]) + 1))
    return t


def write_times(path: str | Path, stamps: np.ndarray) -> Path:
    """Write timestamps (N,) one per line (atomic)."""
    return atomic_write_text(path, "".join(f"{float(t)!r}\n" for t in np.asarray(stamps).reshape(-1)))


def read_trajectory(path: str | Path, times: str | Path | None = None) -> Trajectory:
    """Read a KITTI or TUM trajectory file, telling them apart by the column count.

    The file is parsed once. KITTI files carry no timestamps: they come from ``times`` when
    given, else the frame index is used as the stamp.
    """
    path = Path(path)
    table = read_numeric_table(path, (8, 12), "trajectory")
    if len(table.values) == 0:
        raise InputFileError(path, "no poses in file")
    if table.values.shape[1] == 8:
        return _tum(table)
    poses = _kitti_poses(table)
    stamps = read_times(times) if times is not None else np.arange(len(poses), dtype=np.float64)
    if len(stamps) != len(poses):
        raise InputFileError(path, f"{len(poses)} poses but {len(stamps)} timestamps in {times}")
    return Trajectory(stamps, poses)
