"""NCLT (University of Michigan North Campus Long-Term) reader.

Published layout, as the downloads unpack (``DATE`` like ``2012-01-08``)::

    images/DATE/lb3/Cam0..Cam5/<utime>.tiff        Ladybug3 images, 1616x1232, stored sideways
    sensor_data/DATE/odometry_mu_100hz.csv         utime,x,y,z,roll,pitch,yaw (wheel odometry poses)
    sensor_data/DATE/odometry_cov_100hz.csv        utime + 21 upper-triangular entries of a 6x6 covariance
    sensor_data/DATE/wheels.csv                    utime,v_left,v_right (m/s)
    sensor_data/DATE/ms25.csv                      utime,mag xyz,accel xyz,rot_r,rot_p,rot_h (rad/s)
    ground_truth/groundtruth_DATE.csv              utime,x,y,z,roll,pitch,yaw (no header)
    cam_params/K_camN.csv, x_lb3_cN.csv            3x3 intrinsics; x,y,z,roll,pitch,yaw (degrees)

``utime`` is microseconds. The sequence directory is the one holding ``lb3/`` (e.g.
``images/DATE``, or a folder ``DATE`` into which a user unpacked everything); the other files
are looked for beside it, in ``sensor_data[/DATE]``, ``ground_truth`` and ``cam_params`` at
that level or up to two levels above (or pass ``sensor_dir=``, ``gt_file=``, ``calib_dir=``).

Frames and calibration:

- NCLT's body frame is x forward, y right, z down, and so are its ground-truth and
  odometry worlds; poses ``T`` become ours as ``F T F`` (F = diag(1, -1, -1)), so a right
  turn (positive NCLT yaw) is a negative yaw here. Euler angles: ``Rz(yaw) Ry(pitch) Rx(roll)``.
- ``T_body_cam = T_ours_nclt @ T_body_lb3 @ T_lb3_camN``, with NCLT's published
  ``x_body_lb3 = (0.035, 0.002, -1.23, -179.93, -0.23, 0.50)`` and ``x_lb3_camN`` from
  cam_params; NCLT's body origin is taken ``body_height`` metres above the ground (default 0,
  an assumption: NCLT does not publish it).
- Images: K_camN is for the undistorted images in their stored (sideways) orientation.
  The reader rotates each image 90° clockwise (``rotate="cw"``; "ccw" or "none" possible)
  and rotates K and ``T_body_cam`` with it (:func:`bevfg.data.base.rotate_camera_90`); then
  the optional crop/resize. The images are expected already undistorted (NCLT's
  ``undistort.py``); raw lb3 images make K approximate.
- Ground truth at each frame: the nearest ground-truth sample within ``gt_tolerance`` seconds
  (frames without one have NaN poses, ``gt_valid`` False); rows with NaN are dropped.
- ``wheel``: speed and yaw rate from consecutive ``odometry_mu_100hz`` poses (at the
  midpoint times), or, without that file, from ``wheels.csv`` with ``wheel_track`` metres
  between the wheels. ``imu.gyro_z = -rot_h`` of ms25.csv (z down -> up).
- ``extras``: ``odometry`` (t, (M, 4, 4) poses in our axes, (M, 6, 6) covariance in our
  axes, order x, y, z, roll, pitch, yaw), ``wheels`` (t, v_left, v_right), ``date``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bevfg.data.base import (
    Preprocess,
    Sequence,
    associate_nearest,
    read_image_rgb,
    rotate_camera_90,
    rotate_image_90,
)
from bevfg.data.files import find_first, note, read_csv_table, require_images, require_increasing, search_roots
from bevfg.data.frames import T_frd_flu, frd_to_flu, note_missing_gt, poses_at_frames, xyzrpy_to_se3
from bevfg.errors import InputFileError, MissingFileError
from bevfg.geometry import se2_xyt, se3_inverse, se3_to_se2, wrap_angle
from bevfg.types import Camera, ImuLog, WheelLog

__all__ = ["X_BODY_LB3", "is_nclt_dir", "open_nclt", "read_nclt_poses"]

#: NCLT's published Ladybug3-head pose in the body frame: x, y, z (m), roll, pitch, yaw (deg).
X_BODY_LB3 = (0.035, 0.002, -1.23, -179.93, -0.23, 0.50)
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")


def is_nclt_dir(path: Path) -> bool:
    """An NCLT sequence: a ``lb3/`` folder with ``Cam*`` subfolders."""
    lb3 = Path(path) / "lb3"
    return lb3.is_dir() and any(c.is_dir() and c.name.startswith("Cam") for c in lb3.iterdir())


def _date_of(root: Path) -> str | None:
    for part in (root.name, root.parent.name):
        if _DATE.fullmatch(part):
            return part
    hits = sorted(root.glob("groundtruth_*.csv")) + sorted((root / "ground_truth").glob("groundtruth_*.csv"))
    if hits:
        m = _DATE.search(hits[0].name)
        return m.group(0) if m else None
    return None


def _search_dirs(root: Path, sub: str, date: str | None) -> list[Path]:
    """``sub[/date]`` and ``sub`` in ``root`` and up to two levels above, in that order."""
    out = []
    for base in search_roots(root):
        out += [base / sub / date] if date else []
        out += [base / sub]
    return out


def read_nclt_poses(path: Path, what: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``utime,x,y,z,roll,pitch,yaw`` -> (t (M,) s, T (M, 4, 4) in NCLT axes, remarks).

    Rows with NaN values are dropped (NCLT ground truth has a few); timestamps must increase.
    """
    data, lines = read_csv_table(path, 7, what)
    finite = np.all(np.isfinite(data), axis=1)
    remarks = []
    if not finite.all():
        remarks.append(f"{path}: dropped {int((~finite).sum())} rows with NaN values")
        data, lines = data[finite], lines[finite]
    if len(data) == 0:
        raise InputFileError(path, f"no finite rows in {what}")
    require_increasing(path, data[:, 0], lines)
    return data[:, 0] * 1e-6, xyzrpy_to_se3(data[:, 1:7]), remarks


def _read_cov(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """odometry_cov_100hz.csv -> (t (M,), cov (M, 6, 6) in NCLT axes)."""
    data, _ = read_csv_table(path, 22, "NCLT odometry covariance")
    iu = np.triu_indices(6)
    cov = np.zeros((len(data), 6, 6))
    cov[:, iu[0], iu[1]] = data[:, 1:]
    cov = cov + np.swapaxes(cov, 1, 2) - cov * np.eye(6)  # mirror the upper triangle
    return data[:, 0] * 1e-6, cov


def _camera(calib_dir: Path, cam: str, width: int, height: int, body_height: float) -> Camera:
    n = cam.removeprefix("Cam")
    K_file, x_file = calib_dir / f"K_cam{n}.csv", calib_dir / f"x_lb3_c{n}.csv"
    for f in (K_file, x_file):
        if not f.is_file():
            raise MissingFileError(f, f"NCLT calibration of {cam} (cam_params)")
    K, _ = read_csv_table(K_file, 3, "NCLT intrinsics")
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputFileError(K_file, f"expected a 3x3 intrinsics matrix with positive focal lengths, got {K.tolist()}")
    x, _ = read_csv_table(x_file, 6, "NCLT camera extrinsics")
    if x.shape != (1, 6):
        raise InputFileError(
            x_file, f"expected one line of 6 values (x, y, z, roll, pitch, yaw in degrees), got {x.shape[0]}"
        )
    T_body_lb3 = xyzrpy_to_se3(np.array(X_BODY_LB3), degrees=True)
    T_lb3_cam = xyzrpy_to_se3(x[0], degrees=True)
    T_ours_nclt = se3_inverse(T_frd_flu(body_height))  # NCLT body point -> our body frame
    return Camera(K, T_ours_nclt @ T_body_lb3 @ T_lb3_cam, width, height)


def _wheel_from_odometry(t: np.ndarray, T: np.ndarray) -> WheelLog:
    """Speed and yaw rate from consecutive odometry poses (ours), at the midpoint times."""
    rel = se3_inverse(T[:-1]) @ T[1:]
    xyt = se2_xyt(se3_to_se2(rel))
    dt = np.diff(np.round(t * 1e6)) * 1e-6  # from whole microseconds: exact intervals
    return WheelLog(0.5 * (t[:-1] + t[1:]), xyt[:, 0] / dt, wrap_angle(xyt[:, 2]) / dt)


def open_nclt(
    path: str | Path,
    camera: str = "Cam5",
    rotate: str = "cw",
    crop: tuple[int, int, int, int] | None = None,
    resize: tuple[int, int] | None = None,
    gt_tolerance: float = 0.05,
    body_height: float = 0.0,
    wheel_track: float = 0.562,
    sensor_dir: str | Path | None = None,
    gt_file: str | Path | None = None,
    calib_dir: str | Path | None = None,
) -> Sequence:
    """Open one NCLT date.

    Args:
        path: the directory holding ``lb3/`` (``images/DATE``).
        camera: Ladybug camera folder, "Cam1" … "Cam5" (Cam5 looks forward).
        rotate: "cw" (default: upright images), "ccw" or "none".
        crop, resize: preprocessing after the rotation, pixels.
        gt_tolerance: largest |t_frame - t_gt| accepted, seconds.
        body_height: NCLT body origin above the ground, metres (not published; 0 assumed).
        wheel_track: distance between the wheels, metres (only for wheels.csv -> yaw rate).
        sensor_dir, gt_file, calib_dir: explicit locations instead of the search.
    """
    root = Path(path)
    if not is_nclt_dir(root):
        raise MissingFileError(root / "lb3", "NCLT Ladybug3 folder (lb3/Cam1..Cam5)")
    if rotate not in ("cw", "ccw", "none"):
        raise ValueError(f"rotate must be 'cw', 'ccw' or 'none', got {rotate!r}")
    notes: list[str] = []
    date = _date_of(root)
    images, stamps = _frames(root, camera)
    cam = _rotated_camera(root, camera, images[0], calib_dir, rotate, body_height)
    gt_path = Path(gt_file) if gt_file is not None else _find_gt(root, date)
    gt, valid = _ground_truth(root, date, gt_path, stamps, gt_tolerance, body_height, notes)
    sdirs = [Path(sensor_dir)] if sensor_dir is not None else [root, *_search_dirs(root, "sensor_data", date)]
    extras: dict = {"date": date, "camera_name": camera, "gt_file": gt_path}
    wheel, imu = _sensor_logs(sdirs, body_height, wheel_track, extras)

    pre = Preprocess(crop=crop, resize=resize)
    return Sequence(
        name=date or root.name,
        root=root,
        kind="nclt",
        stamps=stamps,
        camera=pre.camera(cam),
        image_paths=images,
        gt_poses=gt,
        gt_valid=valid,
        wheel=wheel,
        imu=imu,
        preprocess=pre,
        extras=extras,
        notes=notes,
        raw_loader=_image_loader(rotate),
    )


def _frames(root: Path, camera: str) -> tuple[list[Path], np.ndarray]:
    """(image files in time order, (N,) their times in seconds) from ``lb3/CamN/<utime>.tiff``."""
    images = require_images(root / "lb3" / camera, "*.tiff", f"NCLT {camera}")
    try:
        utimes = np.array([int(p.stem) for p in images], dtype=np.int64)
    except ValueError:
        bad = next(p for p in images if not p.stem.isdigit())
        raise InputFileError(bad, "NCLT image names must be <utime>.tiff (microseconds)") from None
    order = np.argsort(utimes)
    return [images[i] for i in order], utimes[order] * 1e-6


def _rotated_camera(
    root: Path, camera: str, first: Path, calib_dir: str | Path | None, rotate: str, body_height: float
) -> Camera:
    """The camera of the images as :func:`_image_loader` returns them: the native (stored)
    size from the first image, cam_params' calibration, then the rotation."""
    img = read_image_rgb(first)
    cdir = Path(calib_dir) if calib_dir is not None else find_first(_search_dirs(root, "cam_params", None))
    if cdir is None:
        raise MissingFileError(root / "cam_params", "NCLT cam_params folder (K_camN.csv, x_lb3_cN.csv)")
    cam = _camera(cdir, camera, img.shape[1], img.shape[0], body_height)
    if rotate != "none":
        cam = rotate_camera_90(cam, clockwise=rotate == "cw")
    return cam


def _image_loader(rotate: str) -> Callable[[Path], np.ndarray]:
    """Raw loader of the sequence: read the stored image, then rotate it as ``rotate`` says."""
    clockwise = rotate == "cw"

    def load(p: Path) -> np.ndarray:
        img = read_image_rgb(p)
        return img if rotate == "none" else rotate_image_90(img, clockwise)

    return load


def _find_gt(root: Path, date: str | None) -> Path | None:
    """``groundtruth_DATE.csv`` beside ``root`` or in a ``ground_truth/`` up to two levels above."""
    if date is None:
        return None
    return find_first([d / f"groundtruth_{date}.csv" for d in [root, *_search_dirs(root, "ground_truth", None)]])


def _ground_truth(
    root: Path,
    date: str | None,
    gt_path: Path | None,
    stamps: np.ndarray,
    tolerance: float,
    body_height: float,
    notes: list[str],
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(re-based body poses (N, 4, 4), valid (N,)): the nearest ground truth at each frame;
    (None, None), noted, without a ground-truth file."""
    if gt_path is None:
        note(notes, f"{root}: no groundtruth_{date or 'DATE'}.csv found", warn=False)
        return None, None
    t_gt, T_gt, remarks = read_nclt_poses(gt_path, "NCLT ground truth")
    for r in remarks:
        note(notes, r, warn=False)
    gt, valid = poses_at_frames(stamps, t_gt, frd_to_flu(T_gt, body_height), tolerance)
    note_missing_gt(notes, gt_path, valid, tolerance)
    return gt, valid


def _sensor_logs(
    sdirs: list[Path], body_height: float, wheel_track: float, extras: dict
) -> tuple[WheelLog | None, ImuLog | None]:
    """(wheel, imu) from the first of ``sdirs`` holding each file; the odometry poses and
    covariance and the raw wheel speeds go into ``extras``.

    ``wheel`` comes from odometry_mu_100hz.csv, else from wheels.csv; ``imu`` from ms25.csv.
    """
    wheel = imu = None
    odo = find_first([d / "odometry_mu_100hz.csv" for d in sdirs])
    if odo is not None:
        extras["odometry"] = _read_odometry(odo, body_height)
        if len(extras["odometry"]["t"]) > 1:
            wheel = _wheel_from_odometry(extras["odometry"]["t"], extras["odometry"]["poses"])
    wheels_file = find_first([d / "wheels.csv" for d in sdirs])
    if wheels_file is not None:
        w, _ = read_csv_table(wheels_file, 3, "NCLT wheels")
        tw, vl, vr = w[:, 0] * 1e-6, w[:, 1], w[:, 2]
        extras["wheels"] = {"t": tw, "v_left": vl, "v_right": vr}
        if wheel is None:
            wheel = WheelLog(tw, 0.5 * (vl + vr), (vr - vl) / wheel_track, vl, vr)
    ms25 = find_first([d / "ms25.csv" for d in sdirs])
    if ms25 is not None:
        m, lines = read_csv_table(ms25, 10, "NCLT ms25 IMU")
        require_increasing(ms25, m[:, 0], lines)
        imu = ImuLog(m[:, 0] * 1e-6, -m[:, 9])  # rot_h about z down -> yaw rate about z up
    return wheel, imu


def _read_odometry(path: Path, body_height: float) -> dict:
    """odometry_mu_100hz.csv (+ odometry_cov_100hz.csv beside it) -> ``{"t", "poses", "cov"}``
    in our axes: (M,) s, (M, 4, 4), (M, 6, 6) or None (order x, y, z, roll, pitch, yaw)."""
    t_o, T_o, _ = read_nclt_poses(path, "NCLT odometry")
    T_o = frd_to_flu(T_o, body_height)
    cov_file = path.with_name("odometry_cov_100hz.csv")
    cov = None
    if cov_file.is_file():
        t_c, cov_nclt = _read_cov(cov_file)
        idx, ok = associate_nearest(t_o, t_c, 0.005)
        F = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])  # (x, y, z, roll, pitch, yaw) FRD -> FLU
        cov = np.full((len(t_o), 6, 6), np.nan)
        cov[ok] = F @ cov_nclt[idx[ok]] @ F
    return {"t": t_o, "poses": T_o, "cov": cov}
