"""KITTI raw recordings: one drive of the synced, rectified data with its OXTS and calibration.

Layout (``DATE`` e.g. ``2011_09_26``)::

    DATE/calib_cam_to_cam.txt     S_rect_0N, P_rect_0N, R_rect_00 (rectified cameras)
    DATE/calib_velo_to_cam.txt    R, T: Velodyne -> unrectified camera 0
    DATE/calib_imu_to_velo.txt    R, T: OXTS unit -> Velodyne
    DATE/DATE_drive_NNNN_sync/image_0N/data/%010d.png + image_0N/timestamps.txt
    DATE/DATE_drive_NNNN_sync/oxts/data/%010d.txt + oxts/timestamps.txt (+ dataformat.txt)

The calibration files are looked for in the drive directory, then in its parent (the date
directory). A drive directory, one of its ``image_0N`` folders (that camera), or a date
directory holding a single drive can be opened; a date directory with several drives is an
error naming them (:func:`resolve_drive`), and :func:`bevfg.data.list_sequences` lists each.

What the sequence holds:

- Images of one camera (``camera=``: ``image_00`` by default; ``image_01`` grey right,
  ``image_02`` / ``image_03`` colour), frame k = ``data/%010d.png`` for line k + 1 of its
  ``timestamps.txt``. ``K`` = ``P_rect_0N[:, :3]``, size ``S_rect_0N`` (checked against the
  first image). The rectified cameras share camera 0's orientation; camera N sits at
  ``-K^-1 P_rect_0N[:, 3]`` in rectified camera 0, which is mounted as in the odometry reader:
  ``T_body_cam0 = bevfg.geometry.T_BODY_CAM_FORWARD`` (level, 1.65 m above the ground), or
  with ``body="imu"`` in the OXTS unit's axes at the calibration's tilt
  (:meth:`RawCalib.T_body_cam0`).
- Clock: seconds since the first image of the chosen camera. The OXTS packets' stamps are on
  the same clock (both are the recording computer's), a few ms from the frames'; the raw
  packets, with their own times, are in ``extras["oxts"]``.
- Ground truth (:mod:`bevfg.data.oxts`): OXTS poses, geodesically interpolated at the frame
  times, moved into rectified camera 0 with ``T_rect0_imu = R_rect_00 T_cam0_velo T_velo_imu``
  (``T_c(k) = T_rect0_imu T_imu(k) T_rect0_imu^-1``, the odometry benchmark's camera-0 form,
  kept in ``extras["gt_camera_poses"]``), then body poses ``camera_to_body(T_c, T_body_cam0)``
  re-based at the first frame.
- ``imu`` and ``wheel`` are sampled at the frame times (linear in time between the packets,
  the nearest packet at the ends), so every frame interval is covered.
- ``imu``: the OXTS rates ``wx, wy, wz`` rotated into the body axes by
  ``R_body_imu = R_body_cam0 R_rect0_imu`` (a fraction of a degree on the shipped rig);
  ``extras["imu_accel"]`` (M, 3): ``ax, ay, az`` rotated the same way, m/s^2.
- ``wheel``: a speed-only log (``omega`` None: the yaw comes from the gyro), ``v`` = the OXTS
  forward velocity ``vf`` and ``v_lat`` its lateral one (``vf``, ``vl`` turned by the mount's yaw
  into the body axes); also ``extras["speed"] = {"t", "v_forward", "v_lateral"}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.data.base import Preprocess, Sequence, rebase_poses
from bevfg.data.files import note, png_size
from bevfg.data.oxts import interpolate_poses, oxts_poses, read_devkit_stamps, read_oxts_packets
from bevfg.errors import InputFileError, MissingFileError
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, se3, se3_inverse
from bevfg.types import Camera, ImuLog, WheelLog

__all__ = [
    "CALIB_FILES",
    "CAMERAS",
    "RawCalib",
    "drives_in",
    "is_drive_dir",
    "is_kitti_raw_dir",
    "open_kitti_raw",
    "read_calib_file",
    "read_raw_calib",
    "resolve_drive",
]

#: Camera folders of a drive: grey left, grey right, colour left, colour right.
CAMERAS = ("image_00", "image_01", "image_02", "image_03")
CALIB_FILES = ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt")
#: Height of camera 0 above the ground, m (the KITTI rig's, as ``T_BODY_CAM_FORWARD``).
CAMERA_HEIGHT_M = float(T_BODY_CAM_FORWARD[2, 3])
#: Largest time, seconds, a frame may lie outside the OXTS packets' span and keep ground truth.
GT_TOLERANCE_S = 0.05


# -------------------------------------------------------------------------- detection


def is_drive_dir(path: Path) -> bool:
    """A KITTI raw drive: an ``image_0N/data`` or ``oxts/data`` folder."""
    path = Path(path)
    return any((path / c / "data").is_dir() for c in CAMERAS) or (path / "oxts" / "data").is_dir()


def is_kitti_raw_dir(path: Path) -> bool:
    """A drive directory, or one camera folder (``image_0N``) of one."""
    path = Path(path)
    return is_drive_dir(path) or (path.name in CAMERAS and (path / "data").is_dir() and is_drive_dir(path.parent))


def drives_in(path: Path) -> list[Path]:
    """The drive directories directly inside a (date) directory, sorted."""
    path = Path(path)
    if not path.is_dir():
        return []
    return sorted(c for c in path.iterdir() if c.is_dir() and not c.name.startswith(".") and is_drive_dir(c))


def resolve_drive(path: Path) -> Path | None:
    """The drive a path names: itself, a date directory's only drive, or the only drive of the
    date directories inside it (a KITTI raw root); None if none of these.

    A directory whose drives (its own, else its date directories') are several raises
    InputFileError naming them.
    """
    path = Path(path)
    if is_kitti_raw_dir(path):
        return path
    drives = drives_in(path)
    if not drives and path.is_dir():  # a root of date directories
        subdirs = sorted(c for c in path.iterdir() if c.is_dir() and not c.name.startswith("."))
        drives = [d for c in subdirs for d in drives_in(c)]
    if len(drives) > 1:
        names = ", ".join(str(d.relative_to(path)) for d in drives)
        raise InputFileError(
            path,
            f"holds {len(drives)} KITTI raw drives ({names}); open one drive directory "
            "(`bevfg data check`, `data list` and `train` take the date directory and read each drive)",
        )
    return drives[0] if drives else None


# ------------------------------------------------------------------------ calibration


def read_calib_file(path: Path) -> dict[str, tuple[str, int]]:
    """A devkit calibration file -> {key: (value text, 1-based line)} (``key: values`` lines)."""
    out = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise InputFileError(path, f"expected 'key: values', got {line.strip()[:40]!r}", lineno)
        out[key.strip()] = (value, lineno)
    return out


def _values(path: Path, calib: dict[str, tuple[str, int]], key: str, n: int) -> np.ndarray:
    if key not in calib:
        raise InputFileError(path, f"no {key} entry (has: {', '.join(calib)})")
    text, lineno = calib[key]
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        raise InputFileError(path, f"non-numeric value in {key}", lineno) from None
    if len(v) != n or not np.all(np.isfinite(v)):
        raise InputFileError(path, f"{key} needs {n} finite numbers, found {len(v)}", lineno)
    return v


def _rigid(path: Path, calib: dict[str, tuple[str, int]]) -> np.ndarray:
    R = _values(path, calib, "R", 9).reshape(3, 3)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise InputFileError(path, "R is not a rotation", calib["R"][1])
    return se3(R, _values(path, calib, "T", 3))


@dataclass(frozen=True)
class RawCalib:
    """A date's calibration.

    Attributes:
        P_rect: camera folder -> (3, 4) rectified projection ``P_rect_0N``.
        size: camera folder -> (width, height) of the rectified images ``S_rect_0N``.
        T_rect0_imu: (4, 4) OXTS frame -> rectified camera 0, ``R_rect_00 T_cam0_velo T_velo_imu``.
        files: the three files read.
    """

    P_rect: dict[str, np.ndarray]
    size: dict[str, tuple[int, int]]
    T_rect0_imu: np.ndarray
    files: tuple[Path, ...]

    def T_body_cam0(self, body: str) -> np.ndarray:
        """(4, 4) rectified camera 0 in the body: ``body`` "camera" (level, as KITTI odometry) or "imu".

        "imu": the body's axes are the OXTS unit's (x forward, y left, z up), its origin
        ``CAMERA_HEIGHT_M`` below camera 0 along them; the camera's tilt is the calibration's.
        """
        if body == "camera":
            return T_BODY_CAM_FORWARD.copy()
        if body == "imu":
            return se3(self.T_rect0_imu[:3, :3].T, [0.0, 0.0, CAMERA_HEIGHT_M])
        raise ValueError(f"unknown KITTI raw body frame {body!r}; choose 'camera' or 'imu'")

    def camera(self, folder: str, body: str = "camera") -> Camera:
        """The rectified camera of ``folder`` mounted on the body (see the module docstring)."""
        P = self.P_rect[folder]
        K = P[:, :3].copy()
        offset = se3(np.eye(3), -np.linalg.solve(K, P[:, 3]))  # T_rect0_rectN
        width, height = self.size[folder]
        return Camera(K, self.T_body_cam0(body) @ offset, width, height)


def _find_calib(drive: Path, name: str) -> Path:
    for d in (drive, drive.parent):
        if (d / name).is_file():
            return d / name
    raise MissingFileError(drive.parent / name, f"KITTI raw calibration (looked in {drive} and its date directory)")


def read_raw_calib(drive: Path) -> RawCalib:
    """The three calibration files of a drive (beside it or in its date directory)."""
    f_cam, f_velo, f_imu = (_find_calib(Path(drive), n) for n in CALIB_FILES)
    cam = read_calib_file(f_cam)
    P_rect, size = {}, {}
    for k, folder in enumerate(CAMERAS):
        P_rect[folder] = _values(f_cam, cam, f"P_rect_0{k}", 12).reshape(3, 4)
        w, h = _values(f_cam, cam, f"S_rect_0{k}", 2)
        size[folder] = (round(w), round(h))
        if P_rect[folder][0, 0] <= 0 or P_rect[folder][1, 1] <= 0 or min(size[folder]) <= 0:
            raise InputFileError(f_cam, f"P_rect_0{k} / S_rect_0{k}: non-positive focal length or size")
    R_rect = se3(_values(f_cam, cam, "R_rect_00", 9).reshape(3, 3), np.zeros(3))
    T_cam0_velo = _rigid(f_velo, read_calib_file(f_velo))
    T_velo_imu = _rigid(f_imu, read_calib_file(f_imu))
    return RawCalib(P_rect, size, R_rect @ T_cam0_velo @ T_velo_imu, (f_cam, f_velo, f_imu))


# ----------------------------------------------------------------------------- reader


def _camera_folder(path: Path, camera: str | int | None) -> tuple[Path, str]:
    """(drive directory, camera folder) from the opened path and the ``camera`` option."""
    drive, named = (path.parent, path.name) if path.name in CAMERAS and not is_drive_dir(path) else (path, None)
    if camera is None:
        return drive, named or "image_00"
    text = str(camera)
    folder = text if text in CAMERAS else f"image_{int(text):02d}" if text.isdigit() else text
    if folder not in CAMERAS:
        raise ValueError(f"unknown KITTI raw camera {camera!r}; choose from {', '.join(CAMERAS)} (or 0..3)")
    if named is not None and named != folder:
        raise ValueError(f"{path} is camera {named}, but camera={camera!r} was asked for")
    return drive, folder


def open_kitti_raw(
    path: str | Path,
    camera: str | int | None = None,
    crop: tuple[int, int, int, int] | None = None,
    resize: tuple[int, int] | None = None,
    gt_tolerance: float = GT_TOLERANCE_S,
    body: str = "camera",
) -> Sequence:
    """Open one KITTI raw drive (see the module docstring for what is read and how).

    Args:
        path: a drive directory, one of its ``image_0N`` folders, or a date directory with one drive.
        camera: ``image_00`` (default; or the folder opened), ``image_01``, ``image_02``,
            ``image_03``, or 0..3.
        crop: (left, top, width, height) crop of the rectified image, pixels.
        resize: (width, height) after the crop.
        gt_tolerance: seconds a frame may lie outside the OXTS span and keep ground truth.
        body: the body frame: "camera" (camera 0 level, as for KITTI odometry) or "imu"
            (the OXTS unit's axes, camera tilt from the calibration).
    Returns:
        Sequence with kind "kitti_raw".
    """
    path = Path(path)
    resolved = resolve_drive(path)
    if resolved is None:
        raise InputFileError(path, f"not a KITTI raw drive (no {', '.join(CAMERAS)} or oxts folder with data/)")
    drive, folder = _camera_folder(resolved, camera)
    calib = read_raw_calib(drive)
    notes: list[str] = []
    t_abs, images = _frames(drive, folder, notes)
    camera_model = _checked_camera(calib, folder, body, images, calib.files[0])
    stamps = t_abs - t_abs[0]
    extras: dict = {"calib": calib, "image_dir": folder, "clock_origin_posix_s": float(t_abs[0])}
    gt = wheel = imu = None
    if (drive / "oxts").is_dir():
        T_bc = calib.T_body_cam0(body)
        gt, wheel, imu = _from_oxts(drive / "oxts", t_abs[0], stamps, calib, T_bc, gt_tolerance, extras, notes)
    else:
        note(notes, f"{drive}: no oxts/ folder: no ground truth, IMU or speed log", stacklevel=3)
    pre = Preprocess(crop=crop, resize=resize)
    return Sequence(
        name=drive.name,
        root=drive,
        kind="kitti_raw",
        stamps=stamps,
        camera=pre.camera(camera_model),
        image_paths=images,
        gt_poses=gt,
        wheel=wheel,
        imu=imu,
        preprocess=pre,
        extras=extras,
        notes=notes,
    )


def _frames(drive: Path, folder: str, notes: list[str]) -> tuple[np.ndarray, list[Path]]:
    """(POSIX stamps (N,), image files (N,)) of a camera: one ``%010d.png`` per stamp line."""
    cam_dir = drive / folder
    if not (cam_dir / "data").is_dir():
        have = [c for c in CAMERAS if (drive / c / "data").is_dir()]
        raise MissingFileError(cam_dir / "data", f"camera folder (the drive has: {', '.join(have) or 'none'})")
    stamps_file = cam_dir / "timestamps.txt"
    t = read_devkit_stamps(stamps_file, f"{folder} timestamps")
    images = [cam_dir / "data" / f"{k:010d}.png" for k in range(len(t))]
    n_files = sum(1 for _ in (cam_dir / "data").glob("*.png"))
    if n_files > len(t):
        raise InputFileError(stamps_file, f"{len(t)} timestamps for {n_files} images in {cam_dir / 'data'}")
    missing = [p for p in images if not p.is_file()]
    if missing:
        msg = f"{cam_dir / 'data'}: {len(missing)} of {len(images)} images missing (first: {missing[0].name})"
        note(notes, msg, stacklevel=4)
    return t, images


def _checked_camera(calib: RawCalib, folder: str, body: str, images: list[Path], calib_file: Path) -> Camera:
    """The calibrated camera, its S_rect size checked against the first image on disk."""
    cam = calib.camera(folder, body)
    first = next((p for p in images if p.is_file()), None)
    if first is None:
        raise MissingFileError(images[0], f"{folder} images")
    size = png_size(first)
    if size != (cam.width, cam.height):
        raise InputFileError(
            first, f"image is {size[0]}x{size[1]}, {calib_file} gives S_rect_0{folder[-1]} = {cam.width}x{cam.height}"
        )
    return cam


def _from_oxts(
    folder: Path,
    t0: float,
    stamps: np.ndarray,
    calib: RawCalib,
    T_body_cam0: np.ndarray,
    tolerance: float,
    extras: dict,
    notes: list[str],
) -> tuple[np.ndarray | None, WheelLog | None, ImuLog | None]:
    """(body ground truth (N, 4, 4), speed log, IMU log) from the OXTS packets (None each without)."""
    cols, t_abs = read_oxts_packets(folder)
    t = t_abs - t0
    extras["oxts"] = {"t": t, **cols}
    if len(t) < 2:
        note(notes, f"{folder}: one OXTS packet: no ground truth, IMU or speed log", stacklevel=4)
        return None, None, None
    T_ci = calib.T_rect0_imu
    T_imu, valid = interpolate_poses(t, oxts_poses(cols), stamps, tolerance)
    T_cam = T_ci @ T_imu @ se3_inverse(T_ci)
    extras["gt_camera_poses"] = rebase_poses(T_cam, valid)
    gt = rebase_poses(camera_to_body(T_cam, T_body_cam0), valid)
    if not valid.all():
        note(notes, f"{folder}: {int((~valid).sum())} frames lie over {tolerance} s outside the packets", stacklevel=4)
    if valid.sum() < 2:
        return gt, None, None
    wheel, imu = _logs_at_frames(cols, t, stamps[valid], T_body_cam0[:3, :3] @ T_ci[:3, :3], extras)
    return gt, wheel, imu


def _logs_at_frames(
    cols: dict[str, np.ndarray], t: np.ndarray, t_frames: np.ndarray, R_bi: np.ndarray, extras: dict
) -> tuple[WheelLog, ImuLog]:
    """Speed and IMU logs at the frame times ``t_frames`` (K,), linear in time between the packets at ``t`` (M,).

    ``R_bi`` (3, 3): OXTS axes -> body axes. The packets lie a few ms from the frames; at
    the ends the nearest packet's values are taken (within the reader's tolerance).
    """

    def at_frames(*names: str) -> np.ndarray:
        return np.stack([np.interp(t_frames, t, cols[n]) for n in names], axis=1)

    w = at_frames("wx", "wy", "wz") @ R_bi.T
    extras["imu_accel"] = at_frames("ax", "ay", "az") @ R_bi.T
    yaw = np.arctan2(R_bi[1, 0], R_bi[0, 0])  # the mount's yaw: OXTS forward -> body forward
    v = at_frames("vf", "vl")
    v_fwd = np.cos(yaw) * v[:, 0] - np.sin(yaw) * v[:, 1]
    v_lat = np.sin(yaw) * v[:, 0] + np.cos(yaw) * v[:, 1]
    extras["speed"] = {"t": t_frames, "v_forward": v_fwd, "v_lateral": v_lat}
    return WheelLog(t_frames, v_fwd, None, v_lat=v_lat), ImuLog(t_frames, w[:, 2], w[:, 0], w[:, 1])
