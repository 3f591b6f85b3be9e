"""KITTI odometry sequences, the KITTI-like snippet, and our simulator's output (same layout).

Layouts read (``D`` is the sequence directory):

- **KITTI odometry**: ``D = .../sequences/NN`` with ``image_2/%06d.png`` (colour, left) or
  ``image_0/%06d.png`` (grayscale, left), ``calib.txt`` (labelled ``P0: …`` … ``Tr: …``),
  ``times.txt`` (seconds) and ground truth at ``.../poses/NN.txt`` (camera-0 poses, world =
  camera 0 at frame 0) if present.
- **Snippet** (``../shared/data/kitti06_snippet``): ``image_0/``, unlabelled ``calib.txt``
  (P0, P1), ``poses.txt`` in ``D`` itself, no ``times.txt`` (10 Hz is assumed, with a warning).
- **Simulator** (``bevfg sim``): the KITTI layout plus ``meta.yaml`` (``T_body_cam`` 4x4,
  ``camera: {width, height, K}``; other keys are ignored), ``wheel.csv``, ``imu.csv``
  (:mod:`bevfg.io.sensors`) and optional ``depth_2/%06d.png`` (uint16 millimetres).
- **KITTI raw OXTS** packets (``D/oxts/data/%010d.txt`` + ``D/oxts/timestamps.txt``, or
  ``oxts_dir=``) give a speed/yaw-rate log: ``wheel = (vf, wu)`` and ``imu.gyro_z = wz``.

Camera and frames:

- Intrinsics come from the calib row of the image folder: ``P2`` for ``image_2``, ``P0``
  for ``image_0`` (per sequence, never one hard-coded K). For the simulator, ``meta.yaml``'s
  camera is used (checked against calib.txt when both are there).
- Real KITTI: ``T_body_cam0 = bevfg.geometry.T_BODY_CAM_FORWARD`` (level camera 1.65 m
  above the ground); camera 2 sits at ``-K^-1 P2[:, 3]`` in camera 0's frame.
- Ground truth: camera-0 poses ``T_wc`` -> body poses with
  :func:`bevfg.geometry.camera_to_body` using camera 0's ``T_body_cam``, re-based so the
  first frame's pose is the identity. For the simulator's flat worlds (``slope: 0``) the
  re-based poses are then levelled on the ground plane the body rides on
  (:func:`bevfg.geometry.ground_plane_frame`): the first pose is the identity up to its own
  pitch, roll and height jitter, and every pose's attitude is the body's over the ground
  (the first frame's jitter, up to 0.2 deg, would otherwise tilt the whole world).

Preprocessing: optional ``crop=(left, top, width, height)`` and ``resize=(width, height)``
(e.g. KITTI 1226x370 -> crop/resize to 1216x384 for the network), intrinsics adjusted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from bevfg.data.base import Preprocess, Sequence
from bevfg.data.files import note, png_size, require_images
from bevfg.data.oxts import read_oxts_packets
from bevfg.errors import InputFileError, MissingFileError
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, ground_plane_frame, se3
from bevfg.io import read_imu_csv, read_kitti_calib, read_kitti_poses, read_times, read_wheel_csv
from bevfg.io.calib import KittiCalib
from bevfg.types import Camera, ImuLog, WheelLog

__all__ = ["is_kitti_dir", "is_sim_dir", "open_kitti", "read_oxts"]

#: Image folders tried in order when none is named, with their calib row.
IMAGE_DIRS = {"image_2": "P2", "image_0": "P0", "image_3": "P3", "image_1": "P1"}
#: Frame rate assumed when a KITTI-like folder has no times.txt.
DEFAULT_RATE_HZ = 10.0


def _image_dir(root: Path, image_dir: str | None) -> str | None:
    if image_dir is not None:
        return image_dir
    return next((d for d in IMAGE_DIRS if (root / d).is_dir()), None)


def is_kitti_dir(path: Path) -> bool:
    """A KITTI-layout sequence: an image_N folder and a calib.txt (or a sim meta.yaml)."""
    path = Path(path)
    return _image_dir(path, None) is not None and ((path / "calib.txt").is_file() or (path / "meta.yaml").is_file())


def is_sim_dir(path: Path) -> bool:
    """Our simulator's output: KITTI layout plus meta.yaml."""
    return is_kitti_dir(path) and (Path(path) / "meta.yaml").is_file()


def _camera_offset(calib: KittiCalib, row: str) -> np.ndarray:
    """T_cam0_camN (4, 4) of a rectified camera: a pure translation -K^-1 P[:, 3]."""
    P = calib.P[row]
    t = np.linalg.solve(P[:, :3], P[:, 3])  # x_camN = x_cam0 + t  ->  camN origin at -t
    return se3(np.eye(3), -t)


def _flat_world(meta: dict) -> bool:
    """Whether a simulator sequence's world has flat ground (``config.world.slope`` 0)."""
    world = (meta.get("config") or {}).get("world") or {}
    return float(world.get("slope", 0.0)) == 0.0


def _read_meta(path: Path) -> tuple[Camera, dict]:
    """meta.yaml -> (camera, raw mapping). Unknown keys are kept in the mapping, not errors."""
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise InputFileError(path, f"invalid YAML: {getattr(e, 'problem', e)}", line) from None
    if not isinstance(meta, dict):
        raise InputFileError(path, "top level must be a mapping")
    for key in ("T_body_cam", "camera"):
        if key not in meta:
            raise InputFileError(path, f"missing key {key!r} (has: {', '.join(map(str, meta))})")
    try:
        T = np.asarray(meta["T_body_cam"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(path, "T_body_cam is not a 4x4 list of numbers") from None
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputFileError(path, f"T_body_cam must be a 4x4 homogeneous matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise InputFileError(path, "T_body_cam's rotation part is not a rotation")
    cam = meta["camera"]
    if not isinstance(cam, dict) or not {"width", "height", "K"} <= set(cam):
        raise InputFileError(path, "camera must be a mapping with width, height and K")
    try:
        K = np.asarray(cam["K"], dtype=np.float64).reshape(3, 3)
        width, height = int(cam["width"]), int(cam["height"])
    except (TypeError, ValueError):
        raise InputFileError(path, "camera.K must be 3x3 numbers, width/height integers") from None
    if K[0, 0] <= 0 or K[1, 1] <= 0 or width <= 0 or height <= 0:
        raise InputFileError(path, f"camera has non-positive focal length or size (K={K.tolist()})")
    return Camera(K, T, width, height), meta


def _find_poses(root: Path) -> Path | None:
    """Ground truth of a sequence dir: ``../../poses/NN.txt`` (KITTI) or ``poses.txt`` beside."""
    candidates = [root.parent.parent / "poses" / f"{root.name}.txt", root / "poses.txt"]
    return next((p for p in candidates if p.is_file()), None)


def open_kitti(
    path: str | Path,
    image_dir: str | None = None,
    crop: tuple[int, int, int, int] | None = None,
    resize: tuple[int, int] | None = None,
    oxts_dir: str | Path | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> Sequence:
    """Open a KITTI odometry sequence, the KITTI-like snippet, or a simulator sequence.

    Args:
        path: the sequence directory (``.../sequences/NN`` or the snippet folder).
        image_dir: image folder name ("image_2", "image_0", …); default: image_2 if present,
            else image_0.
        crop: (left, top, width, height) crop of the native image, pixels.
        resize: (width, height) after the crop.
        oxts_dir: a KITTI raw ``oxts`` folder for speed/yaw rate (default ``path/oxts`` if present).
        rate_hz: frame rate assumed when there is no times.txt.
    Returns:
        Sequence with kind "sim" (meta.yaml present) or "kitti".
    """
    root = Path(path)
    if not root.is_dir():
        raise MissingFileError(root, "sequence directory")
    sim = (root / "meta.yaml").is_file()
    notes: list[str] = []
    folder, row, images = _images(root, image_dir)
    calib = read_kitti_calib(root / "calib.txt") if (root / "calib.txt").is_file() else None
    if sim:
        camera, meta = _sim_camera(root, calib, row, notes)
    else:
        camera, meta = _kitti_camera(root, calib, row, folder, images), None
    # The simulator renders camera 0 only: its poses are of the camera in meta.yaml.
    T_body_cam0 = camera.T_body_cam if sim else T_BODY_CAM_FORWARD
    stamps = _stamps(root, folder, len(images), rate_hz, notes)
    gt, poses_file = _ground_truth(root, folder, len(images), T_body_cam0, meta, notes)
    wheel, imu = _sensor_logs(root, stamps, oxts_dir)
    depth_paths = _depth_paths(root, images, notes) if sim else None

    pre = Preprocess(crop=crop, resize=resize)
    extras = {"calib": calib, "image_dir": folder, "poses_file": poses_file}
    if meta is not None:
        extras["meta"] = meta
    return Sequence(
        name=root.name,
        root=root,
        kind="sim" if sim else "kitti",
        stamps=stamps,
        camera=pre.camera(camera),
        image_paths=images,
        gt_poses=gt,
        wheel=wheel,
        imu=imu,
        depth_paths=depth_paths,
        preprocess=pre,
        extras=extras,
        notes=notes,
    )


def _images(root: Path, image_dir: str | None) -> tuple[str, str, list[Path]]:
    """(image folder name, its calib row, sorted image files) of a sequence directory."""
    folder = _image_dir(root, image_dir)
    if folder is None:
        raise MissingFileError(root / "image_2", "image folder (image_2 or image_0)")
    images = require_images(root / folder, "*.png", f"KITTI {folder}")
    row = IMAGE_DIRS.get(folder)
    if row is None:
        raise ValueError(f"unknown KITTI image folder {folder!r}; expected one of {', '.join(IMAGE_DIRS)}")
    return folder, row, images


def _sim_camera(root: Path, calib: KittiCalib | None, row: str, notes: list[str]) -> tuple[Camera, dict]:
    """The simulator's camera from meta.yaml (a differing calib.txt row is noted and ignored)."""
    camera, meta = _read_meta(root / "meta.yaml")
    if calib is not None and row in calib.P:
        K_calib = calib.intrinsics(row)
        if not np.allclose(K_calib, camera.K, rtol=1e-6, atol=1e-6):
            msg = f"{root}: calib.txt {row} intrinsics differ from meta.yaml camera.K; using meta.yaml"
            note(notes, msg, stacklevel=4)
    return camera, meta


def _kitti_camera(root: Path, calib: KittiCalib | None, row: str, folder: str, images: list[Path]) -> Camera:
    """A real KITTI camera: K from the calib row, mounted at camera 0's level forward pose."""
    if calib is None:
        raise MissingFileError(root / "calib.txt", "KITTI calibration")
    if row not in calib.P:
        raise InputFileError(root / "calib.txt", f"no {row} row for the {folder} images (has {sorted(calib.P)})")
    width, height = png_size(images[0])
    return Camera(calib.intrinsics(row), T_BODY_CAM_FORWARD @ _camera_offset(calib, row), width, height)


def _stamps(root: Path, folder: str, n_images: int, rate_hz: float, notes: list[str]) -> np.ndarray:
    """(N,) frame times, seconds: times.txt, or ``rate_hz`` frames (noted) without it."""
    if (root / "times.txt").is_file():
        stamps = read_times(root / "times.txt")
        if len(stamps) != n_images:
            raise InputFileError(root / "times.txt", f"{len(stamps)} timestamps for {n_images} images in {folder}/")
        return stamps
    note(notes, f"{root}: no times.txt, assuming {rate_hz:g} Hz frames", stacklevel=4)
    return np.arange(n_images) / float(rate_hz)


def _ground_truth(
    root: Path, folder: str, n_images: int, T_body_cam0: np.ndarray, meta: dict | None, notes: list[str]
) -> tuple[np.ndarray | None, Path | None]:
    """(body poses (N, 4, 4) re-based at frame 0, or None; the poses file, or None).

    ``meta``: the simulator's meta.yaml (None for KITTI); a flat world's poses are levelled.
    """
    poses_file = _find_poses(root)
    if poses_file is None:
        note(
            notes,
            f"{root}: no ground truth (looked for {root.parent.parent / 'poses' / (root.name + '.txt')}"
            f" and {root / 'poses.txt'})",
            warn=False,
        )
        return None, None
    T_wc = read_kitti_poses(poses_file)
    if len(T_wc) != n_images:
        raise InputFileError(poses_file, f"{len(T_wc)} poses for {n_images} images in {root / folder}")
    T_wb = camera_to_body(T_wc, T_body_cam0)
    gt = np.linalg.inv(T_wb[0]) @ T_wb  # world = body at frame 0 (exact when T_wc[0] = I)
    gt[0] = np.eye(4)
    if meta is not None and _flat_world(meta):
        # The simulator's world is its first body pose, pitched and rolled by that frame's
        # jitter: level it on the ground the body rides on, so the poses' pitch, roll and
        # height are the body's own (the levelled lift's "true" attitude).
        gt = ground_plane_frame(gt) @ gt
    return gt, poses_file


def _sensor_logs(root: Path, stamps: np.ndarray, oxts_dir: str | Path | None) -> tuple[WheelLog | None, ImuLog | None]:
    """The simulator's wheel.csv / imu.csv, else (per log) KITTI raw OXTS packets, else None."""
    wheel = read_wheel_csv(root / "wheel.csv") if (root / "wheel.csv").is_file() else None
    imu = read_imu_csv(root / "imu.csv") if (root / "imu.csv").is_file() else None
    oxts = Path(oxts_dir) if oxts_dir is not None else root / "oxts"
    if oxts.is_dir() or oxts_dir is not None:
        wheel_oxts, imu_oxts = read_oxts(oxts, stamps)
        wheel = wheel if wheel is not None else wheel_oxts
        imu = imu if imu is not None else imu_oxts
    return wheel, imu


def _depth_paths(root: Path, images: list[Path], notes: list[str]) -> list[Path] | None:
    """The simulator's ``depth_2/`` maps, one per image; None (noted) when any is missing."""
    if not (root / "depth_2").is_dir():
        return None
    depth_paths = [root / "depth_2" / p.name for p in images]
    missing = [p for p in depth_paths if not p.is_file()]
    if missing:
        note(notes, f"{root}: {len(missing)} depth maps missing in depth_2/ (first: {missing[0].name})", stacklevel=4)
        return None
    return depth_paths


# ------------------------------------------------------------------------------- OXTS


def read_oxts(folder: str | Path, frame_stamps: np.ndarray | None = None) -> tuple[WheelLog, ImuLog]:
    """Read KITTI raw OXTS packets -> (speed/yaw-rate log, gyro log).

    ``folder`` holds ``data/%010d.txt`` (30 numbers each, :data:`bevfg.data.oxts.OXTS_FIELDS`)
    and ``timestamps.txt`` (read and checked by :func:`bevfg.data.oxts.read_oxts_packets`).
    The OXTS frame is x forward, y left, z up, like ours: ``v = vf`` (m/s), ``omega = wu``
    (rad/s about the up axis), ``gyro_z = wz``.

    Times: when there is one packet per frame (KITTI raw *synced* data) and
    ``frame_stamps`` is given, the packets take the frame times; otherwise their own
    timestamps, shifted so that the first packet is at ``frame_stamps[0]`` (or 0).
    """
    col, t = read_oxts_packets(Path(folder))
    if frame_stamps is not None and len(frame_stamps) == len(t):
        t = np.asarray(frame_stamps, dtype=np.float64)
    else:
        t = t - t[0] + (float(frame_stamps[0]) if frame_stamps is not None and len(frame_stamps) else 0.0)
    return WheelLog(t, col["vf"], col["wu"]), ImuLog(t, col["wz"], col["wx"], col["wy"])
