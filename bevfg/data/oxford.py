"""Oxford (Radar) RobotCar reader.

Published layout of one traversal ``D`` (e.g. ``2019-01-10-14-36-48-radar-oxford-10k``)::

    D/mono_rear/<utime>.png  (also mono_left, mono_right)   Bayer RGGB, 1024x1024
    D/stereo/centre/<utime>.png  (also stereo/left, right)  Bayer GBRG, 1280x960
    D/mono_rear.timestamps, D/stereo.timestamps             "<utime> <chunk>" per line
    D/gps/ins.csv    header: timestamp,ins_status,latitude,longitude,altitude,northing,easting,
                     down,utm_zone,velocity_north,velocity_east,velocity_down,roll,pitch,yaw
    D/vo/vo.csv      header: source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw

and from the RobotCar SDK (``models/``, ``extrinsics/``; searched in ``D``, its parent and
grandparent, or pass ``models_dir=`` / ``extrinsics_dir=``):

- ``models/<model>.txt``: ``fx fy cx cy`` then the 4x4 ``G_camera_image`` (image axes ->
  camera axes); ``<model>_distortion_lut.bin``: float64 look-up table (2 x H*W: for every
  undistorted pixel, the distorted x then y coordinates). Models: ``mono_rear``,
  ``mono_left``, ``mono_right``, ``stereo_narrow_left`` (centre), ``stereo_wide_left/right``.
- ``extrinsics/<camera>.txt`` and ``extrinsics/ins.txt``: ``x y z roll pitch yaw`` of the
  sensor in the vehicle (= stereo camera) frame, ``p_vehicle = T @ p_sensor`` (the
  maintainers' reading; SDK issue #9), rotation ``Rz(yaw) Ry(pitch) Rx(roll)``.

Timestamps are microseconds (frame stamps here in seconds, same clock).

Frames: the vehicle, camera and INS frames are x forward, y right, z down, and ins.csv is
NED (northing, easting, down, roll, pitch, yaw). Our body frame is the vehicle frame with
axes turned to x forward, y left, z up and its origin ``vehicle_height`` metres below the
stereo camera (default 1.5 m, an estimate: RobotCar does not publish it).
``T_body_cam = T_body_vehicle @ T_vehicle_camera @ G_camera_image``.

Ground truth: INS poses ``T_ned_ins`` -> vehicle poses ``T_ned_ins @ inv(T_vehicle_ins)`` ->
ours, taken at each frame from the nearest INS sample within ``gt_tolerance`` seconds and
re-based at the first frame with ground truth. ``gt_source="vo"`` uses the chained vo.csv
poses instead (relative poses of the source frame in the destination frame, chained as the SDK
does); the VO chain is always available in ``extras["vo"]`` when vo.csv exists. No wheel or
IMU logs are read for RobotCar (``wheel`` and ``imu`` are None).

Images: demosaiced (OpenCV bilinear) and, when the SDK's distortion LUT is found,
undistorted with it (``undistort=True``), so the pinhole K applies; then crop/resize.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from bevfg.data.base import Preprocess, Sequence, rebase_poses
from bevfg.data.files import find_first, note, read_csv_table, require_increasing, search_roots
from bevfg.data.frames import T_frd_flu, frd_to_flu, note_missing_gt, poses_at_frames, xyzrpy_to_se3
from bevfg.errors import InputFileError, MissingFileError, require_file
from bevfg.geometry import se3_inverse
from bevfg.types import Camera

__all__ = ["CAMERAS", "bayer_to_rgb", "is_oxford_dir", "open_oxford", "read_camera_model", "read_ins", "read_vo"]

#: camera folder -> (timestamps file stem, SDK model name, extrinsics file stem, Bayer pattern)
CAMERAS = {
    "mono_rear": ("mono_rear", "mono_rear", "mono_rear", "rggb"),
    "mono_left": ("mono_left", "mono_left", "mono_left", "rggb"),
    "mono_right": ("mono_right", "mono_right", "mono_right", "rggb"),
    "stereo/centre": ("stereo", "stereo_narrow_left", "stereo", "gbrg"),
    "stereo/left": ("stereo", "stereo_wide_left", "stereo", "gbrg"),
    "stereo/right": ("stereo", "stereo_wide_right", "stereo", "gbrg"),
}
# OpenCV names a Bayer pattern by the 2x2 block one pixel in: RGGB sensors are "BayerBG".
_BAYER_CODES = {
    "rggb": cv2.COLOR_BayerBG2RGB,
    "bggr": cv2.COLOR_BayerRG2RGB,
    "gbrg": cv2.COLOR_BayerGR2RGB,
    "grbg": cv2.COLOR_BayerGB2RGB,
}


def is_oxford_dir(path: Path) -> bool:
    """A RobotCar traversal: a camera folder and its ``*.timestamps`` file."""
    path = Path(path)
    return any(
        (path / folder).is_dir() and (path / f"{ts}.timestamps").is_file() for folder, (ts, *_) in CAMERAS.items()
    )


def bayer_to_rgb(raw: np.ndarray, pattern: str) -> np.ndarray:
    """Demosaic an (H, W) Bayer image (pattern named from the top-left 2x2 block) -> (H, W, 3) RGB."""
    return cv2.cvtColor(raw, _BAYER_CODES[pattern])


def read_timestamps(path: Path) -> np.ndarray:
    """``<utime> <chunk>`` lines -> (N,) int64 microseconds."""
    path = require_file(path, "RobotCar timestamps")
    out = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 2 or not fields[0].isdigit():
            raise InputFileError(path, f"expected '<utime> <chunk>', got {line.strip()!r}", lineno)
        out.append(int(fields[0]))
    if not out:
        raise InputFileError(path, "no timestamps")
    t = np.array(out, dtype=np.int64)
    require_increasing(path, t, np.arange(1, len(t) + 1))
    return t


def read_camera_model(models_dir: Path, model: str) -> tuple[np.ndarray, np.ndarray, Path | None]:
    """SDK camera model -> (K (3, 3), G_camera_image (4, 4), LUT path or None)."""
    path = require_file(Path(models_dir) / f"{model}.txt", f"RobotCar camera model {model}")
    lines = [ln.split() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    try:
        vals = [[float(v) for v in ln] for ln in lines]
    except ValueError:
        raise InputFileError(path, "non-numeric value in a camera model") from None
    if len(vals) != 5 or len(vals[0]) != 4 or any(len(r) != 4 for r in vals[1:]):
        raise InputFileError(path, "expected 'fx fy cx cy' then a 4x4 G_camera_image (5 lines of 4 numbers)")
    fx, fy, cx, cy = vals[0]
    if fx <= 0 or fy <= 0:
        raise InputFileError(path, f"focal lengths must be positive, got fx={fx} fy={fy}", 1)
    G = np.array(vals[1:])
    R = G[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or not np.allclose(G[3], [0, 0, 0, 1]):
        raise InputFileError(path, "G_camera_image is not a rigid transform", 2)
    lut = path.with_name(f"{model}_distortion_lut.bin")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K, G, lut if lut.is_file() else None


def read_extrinsics(path: Path) -> np.ndarray:
    """SDK extrinsics ``x y z roll pitch yaw`` -> (4, 4) ``T_vehicle_sensor``."""
    path = require_file(path, "RobotCar extrinsics")
    fields = path.read_text(encoding="utf-8").split()
    if len(fields) != 6:
        raise InputFileError(path, f"expected 6 numbers (x y z roll pitch yaw), found {len(fields)}", 1)
    try:
        return xyzrpy_to_se3(np.array([float(v) for v in fields]))
    except ValueError:
        raise InputFileError(path, "non-numeric value in extrinsics", 1) from None


def read_ins(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gps/ins.csv -> (t (M,) s, T_ned_ins (M, 4, 4), status (M,) str). Columns by header name."""
    path = require_file(path, "RobotCar INS (gps/ins.csv)")
    with open(path, encoding="utf-8", errors="replace") as f:
        header = [h.strip() for h in f.readline().strip().split(",")]
        need = ("timestamp", "northing", "easting", "down", "roll", "pitch", "yaw")
        missing = [c for c in need if c not in header]
        if missing:
            raise InputFileError(path, f"header lacks column(s) {', '.join(missing)} (has: {', '.join(header)})", 1)
        col = {c: header.index(c) for c in need}
        status_col = header.index("ins_status") if "ins_status" in header else None
        t, xyzrpy, status = [], [], []
        for lineno, line in enumerate(f, start=2):
            fields = line.strip().split(",")
            if fields == [""]:
                continue
            if len(fields) != len(header):
                raise InputFileError(path, f"expected {len(header)} values, found {len(fields)}", lineno)
            try:
                t.append(int(fields[col["timestamp"]]))
                xyzrpy.append([float(fields[col[c]]) for c in need[1:]])
            except ValueError:
                raise InputFileError(path, "non-numeric timestamp, position or angle", lineno) from None
            status.append(fields[status_col].strip() if status_col is not None else "")
    if not t:
        raise InputFileError(path, "no INS rows")
    t = np.array(t, dtype=np.int64)
    require_increasing(path, t, np.arange(2, len(t) + 2))  # line 1 is the header
    return t * 1e-6, xyzrpy_to_se3(np.array(xyzrpy)), np.array(status)


def read_vo(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """vo/vo.csv -> (t (M+1,) s, T (M+1, 4, 4)) vehicle poses chained from the relative ones.

    Row k gives the pose of the source frame in the destination frame; the chain starts
    with the identity at the first row's destination time and appends
    ``T_k = T_{k-1} @ rel_k`` at each row's source time (as the SDK's interpolate_vo_poses).
    """
    data, lines = read_csv_table(Path(path), 8, "RobotCar VO", header=True)
    rel = xyzrpy_to_se3(data[:, 2:8])
    T = np.empty((len(data) + 1, 4, 4))
    T[0] = np.eye(4)
    for k in range(len(data)):
        T[k + 1] = T[k] @ rel[k]
    t = np.r_[data[0, 1], data[:, 0]].astype(np.int64)
    require_increasing(path, t, np.r_[lines[0], lines], "source timestamps")
    return t * 1e-6, T


def _undistortion_maps(
    lut: Path | None, width: int, height: int, notes: list[str], mdir: Path, model: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """The SDK LUT as :func:`cv2.remap` maps; None (with a warning) when there is no LUT."""
    if lut is not None:
        return _lut_maps(lut, width, height)
    note(notes, f"{mdir}: no {model}_distortion_lut.bin; images are not undistorted and K is approximate", stacklevel=4)
    return None


def _lut_maps(lut_path: Path, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The SDK's distortion LUT (2 x H*W float64: distorted x then y of every undistorted
    pixel) -> (map_x, map_y) (H, W) float32."""
    lut = np.fromfile(lut_path, dtype=np.float64)
    if lut.size != 2 * width * height:
        raise InputFileError(lut_path, f"distortion LUT has {lut.size} values, expected 2 x {width} x {height}")
    lut = lut.reshape(2, height * width)
    return lut[0].reshape(height, width).astype(np.float32), lut[1].reshape(height, width).astype(np.float32)


def open_oxford(
    path: str | Path,
    camera: str = "mono_rear",
    crop: tuple[int, int, int, int] | None = None,
    resize: tuple[int, int] | None = None,
    undistort: bool = True,
    gt_source: str = "ins",
    gt_tolerance: float = 0.05,
    vehicle_height: float = 1.5,
    models_dir: str | Path | None = None,
    extrinsics_dir: str | Path | None = None,
) -> Sequence:
    """Open one RobotCar traversal with one camera.

    Args:
        path: the traversal directory.
        camera: "mono_rear" (default, as in the paper), "mono_left", "mono_right",
            "stereo/centre", "stereo/left" or "stereo/right".
        crop, resize: preprocessing after demosaicing/undistortion, pixels.
        undistort: apply the SDK LUT when found.
        gt_source: "ins" (gps/ins.csv) or "vo" (vo/vo.csv chained).
        gt_tolerance: largest |t_frame - t_gt| accepted, seconds.
        vehicle_height: stereo camera (vehicle origin) height above the ground, metres.
        models_dir, extrinsics_dir: SDK folders (default: searched beside/above ``path``).
    """
    root = Path(path)
    if camera not in CAMERAS:
        raise ValueError(f"unknown RobotCar camera {camera!r}; choose from {', '.join(CAMERAS)}")
    if gt_source not in ("ins", "vo"):
        raise ValueError(f"gt_source must be 'ins' or 'vo', got {gt_source!r}")
    ts_stem, model, ext_stem, pattern = CAMERAS[camera]
    notes: list[str] = []
    paths, stamps = _frames(root, camera, ts_stem, notes)
    mdir, edir = _sdk_dirs(root, models_dir, extrinsics_dir)
    K, G_camera_image, lut = read_camera_model(mdir, model)
    T_vehicle_camera = _camera_extrinsics(edir, ext_stem, camera)
    T_body_cam = se3_inverse(T_frd_flu(vehicle_height)) @ T_vehicle_camera @ G_camera_image
    width, height = _image_size(paths[0])
    maps = _undistortion_maps(lut, width, height, notes, mdir, model) if undistort else None
    cam = Camera(K, T_body_cam, width, height)

    extras: dict = {"camera_name": camera, "models_dir": mdir, "extrinsics_dir": edir}
    gt, valid = _ground_truth(root, stamps, gt_source, gt_tolerance, vehicle_height, edir, extras, notes)
    pre = Preprocess(crop=crop, resize=resize)
    return Sequence(
        name=root.name,
        root=root,
        kind="oxford",
        stamps=stamps,
        camera=pre.camera(cam),
        image_paths=paths,
        gt_poses=gt,
        gt_valid=valid,
        preprocess=pre,
        extras=extras,
        notes=notes,
        raw_loader=_image_loader(pattern, width, height, maps),
    )


def _frames(root: Path, camera: str, ts_stem: str, notes: list[str]) -> tuple[list[Path], np.ndarray]:
    """(image files, (N,) times in seconds) listed in ``<ts_stem>.timestamps`` and on disk."""
    folder = root / camera
    if not folder.is_dir():
        raise MissingFileError(folder, f"RobotCar {camera} image folder")
    utimes = read_timestamps(root / f"{ts_stem}.timestamps")
    paths = [folder / f"{u}.png" for u in utimes]
    present = np.array([p.is_file() for p in paths])
    if not present.any():
        raise MissingFileError(folder / f"{utimes[0]}.png", f"RobotCar {camera} images listed in {ts_stem}.timestamps")
    if not present.all():
        note(
            notes,
            f"{folder}: {int((~present).sum())} of {len(paths)} images listed in {ts_stem}.timestamps "
            "are not on disk; they are skipped",
            warn=False,
        )
    utimes = utimes[present]
    paths = [p for p, ok in zip(paths, present, strict=True) if ok]
    return paths, utimes * 1e-6


def _sdk_dirs(root: Path, models_dir: str | Path | None, extrinsics_dir: str | Path | None) -> tuple[Path, Path]:
    """The SDK's ``models/`` and ``extrinsics/`` folders: given, or beside/above ``root``."""
    ups = search_roots(root)
    mdir = Path(models_dir) if models_dir is not None else find_first([d / "models" for d in ups])
    edir = Path(extrinsics_dir) if extrinsics_dir is not None else find_first([d / "extrinsics" for d in ups])
    if mdir is None:
        raise MissingFileError(root / "models", "RobotCar SDK camera models folder (models/)")
    if edir is None:
        raise MissingFileError(root / "extrinsics", "RobotCar SDK extrinsics folder (extrinsics/)")
    return mdir, edir


def _camera_extrinsics(edir: Path, ext_stem: str, camera: str) -> np.ndarray:
    """T_vehicle_camera (4, 4) from ``extrinsics/<ext_stem>.txt``; the stereo camera's
    may be absent (the vehicle frame is its frame)."""
    ext_file = edir / f"{ext_stem}.txt"
    if ext_file.is_file():
        return read_extrinsics(ext_file)
    if ext_stem == "stereo":
        return np.eye(4)  # the vehicle frame is the stereo camera's frame
    raise MissingFileError(ext_file, f"RobotCar extrinsics of {camera}")


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of a stored (raw Bayer) image."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise InputFileError(path, "image cannot be decoded (corrupt or not an image)")
    height, width = raw.shape[:2]
    return width, height


def _image_loader(
    pattern: str, width: int, height: int, maps: tuple[np.ndarray, np.ndarray] | None
) -> Callable[[Path], np.ndarray]:
    """Raw loader of the sequence: decode, demosaic (``pattern``), check the size against
    the camera model's and undistort with the LUT ``maps`` when given -> (H, W, 3) uint8 RGB."""

    def load(p: Path) -> np.ndarray:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None or img.size == 0:
            raise InputFileError(p, "image cannot be decoded (corrupt or not an image)")
        if img.dtype != np.uint8:
            img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else img
        if img.ndim == 2:
            rgb = bayer_to_rgb(img, pattern)
        else:
            rgb = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
        if rgb.shape[:2] != (height, width):
            raise InputFileError(p, f"image is {rgb.shape[1]}x{rgb.shape[0]}, the camera model is {width}x{height}")
        if maps is not None:
            rgb = cv2.remap(rgb, maps[0], maps[1], interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return rgb

    return load


def _ground_truth(
    root: Path,
    stamps: np.ndarray,
    gt_source: str,
    tolerance: float,
    vehicle_height: float,
    edir: Path,
    extras: dict,
    notes: list[str],
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(re-based body poses (N, 4, 4), valid (N,)) from the INS or the VO chain, or (None, None).

    The VO chain goes into ``extras["vo"]`` whenever vo.csv exists, the file used into
    ``extras["gt_file"]``.
    """
    vo_file = root / "vo" / "vo.csv"
    if vo_file.is_file():
        t_vo, T_vo = read_vo(vo_file)
        extras["vo"] = {"t": t_vo, "poses": rebase_poses(frd_to_flu(T_vo, vehicle_height))}
    gt = valid = None
    if gt_source == "ins":
        ins_file = root / "gps" / "ins.csv"
        if ins_file.is_file():
            gt, valid = _ins_ground_truth(ins_file, edir / "ins.txt", stamps, tolerance, vehicle_height, notes)
            extras["gt_file"] = ins_file
        else:
            note(notes, f"{root}: no gps/ins.csv (ground truth)", warn=False)
    elif "vo" in extras:
        gt, valid = poses_at_frames(stamps, extras["vo"]["t"], extras["vo"]["poses"], tolerance)
        extras["gt_file"] = vo_file
        note(
            notes,
            f"{vo_file}: ground truth taken from the dataset's visual odometry (not an independent truth)",
            warn=False,
        )
    else:
        note(notes, f"{root}: gt_source='vo' but no vo/vo.csv", warn=False)
    if valid is not None:
        note_missing_gt(notes, root, valid, tolerance)
    return gt, valid


def _ins_ground_truth(
    ins_file: Path, ins_extrinsics: Path, stamps: np.ndarray, tolerance: float, vehicle_height: float, notes: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """INS poses -> vehicle poses ``T_ned_ins @ inv(T_vehicle_ins)`` -> ours at each frame;
    rows without ``INS_SOLUTION_GOOD`` (when ins.csv has a status column) are ignored."""
    t_ins, T_ned_ins, status = read_ins(ins_file)
    T_vehicle_ins = read_extrinsics(ins_extrinsics)
    T_ned_vehicle = T_ned_ins @ se3_inverse(T_vehicle_ins)
    has_status = any(status)
    good = np.array(["GOOD" in s for s in status]) if has_status else np.ones(len(t_ins), dtype=bool)
    if not good.all():
        note(notes, f"{ins_file}: {int((~good).sum())} INS rows without INS_SOLUTION_GOOD are ignored", warn=False)
    return poses_at_frames(stamps, t_ins[good], frd_to_flu(T_ned_vehicle[good], vehicle_height), tolerance)
