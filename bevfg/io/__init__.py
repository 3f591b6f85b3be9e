"""File formats: KITTI and TUM trajectories, KITTI calibration and times, atomic writes.

Readers raise :class:`bevfg.errors.InputFileError` naming the file and line of any
malformed content, and :class:`bevfg.errors.MissingFileError` for a missing file.
"""

from bevfg.io.atomic import atomic_write_bytes, atomic_write_text
from bevfg.io.calib import KittiCalib, read_kitti_calib, write_kitti_calib
from bevfg.io.sensors import read_imu_csv, read_wheel_csv, write_imu_csv, write_wheel_csv
from bevfg.io.trajectory import (
    read_kitti_poses,
    read_times,
    read_trajectory,
    read_tum,
    write_kitti_poses,
    write_times,
    write_tum,
)

__all__ = [
    "KittiCalib",
    "atomic_write_bytes",
    "atomic_write_text",
    "read_imu_csv",
    "read_kitti_calib",
    "read_kitti_poses",
    "read_times",
    "read_trajectory",
    "read_tum",
    "read_wheel_csv",
    "write_imu_csv",
    "write_kitti_calib",
    "write_kitti_poses",
    "write_times",
    "write_tum",
    "write_wheel_csv",
]
