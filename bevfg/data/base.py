"""The one ``Sequence`` interface every dataset reader yields, with its public helpers.

A :class:`Sequence` is plain data plus lazy image loading:

- ``stamps`` (N,) seconds, ``camera`` (:class:`bevfg.types.Camera` of the images that
  :meth:`Sequence.image` returns, i.e. after the reader's preprocessing);
- ``gt_poses`` (N, 4, 4) body poses ``T_Wb`` (body x forward, y left, z up; world = body
  frame of the first frame with ground truth, whose pose is the identity), NaN where a
  frame has no ground truth within the reader's tolerance (``gt_valid`` says which);
- ``wheel`` / ``imu`` logs on the same clock as ``stamps`` (seconds), when the dataset has them.

Preprocessing is one small declarative step (:class:`Preprocess`): a crop in pixels, then
a resize, applied to the image and to the intrinsics together so that ``camera`` always
describes the returned pixels. Dataset-specific steps (NCLT's 90° rotation, Oxford's
demosaicing and undistortion) happen in the reader's raw loader, before this.

Helpers for the readers themselves live beside this module: :mod:`bevfg.data.files`
(file lookup, CSV tables, remarks) and :mod:`bevfg.data.frames` (FRD datasets in our axes).
"""

from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence as _Seq
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from bevfg.errors import InputFileError
from bevfg.geometry import se3_inverse, se3_to_se2
from bevfg.types import Camera, ImuLog, Trajectory, WheelLog

__all__ = [
    "Preprocess",
    "Sequence",
    "associate_nearest",
    "crop_camera",
    "read_image_rgb",
    "rebase_poses",
    "rotate_camera_90",
    "rotate_image_90",
]


# ----------------------------------------------------------------------------- cameras


def crop_camera(camera: Camera, left: int, top: int, width: int, height: int) -> Camera:
    """The camera seen through a crop window: ``width`` x ``height`` pixels from (left, top).

    The principal point moves by the crop offset; focal lengths are unchanged.
    """
    if left < 0 or top < 0 or width <= 0 or height <= 0:
        raise ValueError(f"invalid crop window left={left} top={top} width={width} height={height}")
    if left + width > camera.width or top + height > camera.height:
        raise ValueError(f"crop window {width}x{height}+{left}+{top} exceeds the {camera.width}x{camera.height} image")
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] -= left
    K[1, 2] -= top
    return Camera(K, np.array(camera.T_body_cam, dtype=np.float64), int(width), int(height))


def rotate_camera_90(camera: Camera, clockwise: bool = True) -> Camera:
    """The camera of images rotated by 90° (image rows become columns).

    Pixel convention: integer coordinates at pixel centres (OpenCV). For a clockwise
    rotation of an image H pixels high, pixel (u, v) moves to (H - 1 - v, u); the new
    optical frame is the old one turned about its z axis: ``x_old = y_new``,
    ``y_old = -x_new`` (clockwise), so ``T_body_cam`` gains ``R_old_new`` on the right and
    K becomes ``[[fy, 0, H-1-cy], [0, fx, cx], [0, 0, 1]]`` (skew is assumed zero).
    """
    K = np.asarray(camera.K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    W, H = camera.width, camera.height
    R = np.eye(4)
    if clockwise:
        K_new = np.array([[fy, 0.0, H - 1 - cy], [0.0, fx, cx], [0.0, 0.0, 1.0]])
        R[:3, :3] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    else:
        # (u, v) -> (v, W - 1 - u); x_old = -y_new, y_old = x_new.
        K_new = np.array([[fy, 0.0, cy], [0.0, fx, W - 1 - cx], [0.0, 0.0, 1.0]])
        R[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    return Camera(K_new, np.asarray(camera.T_body_cam, dtype=np.float64) @ R, int(H), int(W))


def rotate_image_90(image: np.ndarray, clockwise: bool = True) -> np.ndarray:
    """Rotate an (H, W[, C]) image by 90°, matching :func:`rotate_camera_90`."""
    code = cv2.ROTATE_90_CLOCKWISE if clockwise else cv2.ROTATE_90_COUNTERCLOCKWISE
    return cv2.rotate(image, code)


@dataclass(frozen=True)
class Preprocess:
    """Crop then resize, applied to images and intrinsics together.

    Attributes:
        crop: (left, top, width, height) in pixels of the reader's raw image, or None.
        resize: (width, height) of the output image, or None (after the crop).
    """

    crop: tuple[int, int, int, int] | None = None
    resize: tuple[int, int] | None = None

    def camera(self, camera: Camera) -> Camera:
        """The camera of preprocessed images."""
        if self.crop is not None:
            camera = crop_camera(camera, *self.crop)
        if self.resize is not None:
            camera = camera.resized(*self.resize)
        return camera

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Preprocess one (H, W[, C]) image."""
        if self.crop is not None:
            left, top, width, height = self.crop
            image = image[top : top + height, left : left + width]
        if self.resize is not None:
            w, h = self.resize
            if (image.shape[1], image.shape[0]) != (w, h):
                shrink = w < image.shape[1] and h < image.shape[0]
                image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        return np.ascontiguousarray(image)

    @property
    def identity(self) -> bool:
        return self.crop is None and self.resize is None


# ------------------------------------------------------------------------------ images


def read_image_rgb(path: str | Path) -> np.ndarray:
    """Read an image file -> (H, W, 3) uint8 RGB; grayscale replicated to 3 channels.

    16-bit images are scaled to 8 bits (>> 8). Raises InputFileError for a file that is
    missing, empty or cannot be decoded, naming it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "image file is missing")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise InputFileError(path, "image cannot be decoded (corrupt or not an image)")
    return _to_rgb8(img, path)


def _to_rgb8(img: np.ndarray, path: Path) -> np.ndarray:
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise InputFileError(path, f"unsupported image dtype {img.dtype}")
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim == 3 and img.shape[2] == 1:
        return np.repeat(img, 3, axis=2)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    raise InputFileError(path, f"unsupported image shape {img.shape}")


# --------------------------------------------------------------------------- timestamps


def associate_nearest(t_query: np.ndarray, t_ref: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-timestamp association with an explicit tolerance.

    Args:
        t_query: (N,) times to look up (any unit, same as ``t_ref``).
        t_ref: (M,) sorted reference times (non-decreasing).
        tolerance: largest accepted |t_query - t_ref[idx]|, same unit; must be >= 0.
    Returns:
        idx: (N,) int index into ``t_ref`` of the nearest sample (-1 where none is in tolerance).
        ok: (N,) bool, True where the nearest sample lies within ``tolerance``.
    """
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    t_query = np.asarray(t_query, dtype=np.float64).reshape(-1)
    t_ref = np.asarray(t_ref, dtype=np.float64).reshape(-1)
    if len(t_ref) == 0:
        return np.full(len(t_query), -1, dtype=np.int64), np.zeros(len(t_query), dtype=bool)
    if np.any(np.diff(t_ref) < 0):
        raise ValueError("reference timestamps must be sorted")
    hi = np.clip(np.searchsorted(t_ref, t_query), 1, len(t_ref) - 1) if len(t_ref) > 1 else np.zeros(len(t_query), int)
    lo = np.maximum(hi - 1, 0)
    take_lo = np.abs(t_query - t_ref[lo]) <= np.abs(t_ref[hi] - t_query)
    idx = np.where(take_lo, lo, hi).astype(np.int64)
    ok = np.abs(t_ref[idx] - t_query) <= tolerance
    idx[~ok] = -1
    return idx, ok


# ------------------------------------------------------------------------------- poses


def rebase_poses(T: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Re-express poses (N, 4, 4) in the frame of the first valid one (which becomes I).

    Invalid rows (``valid`` False) are set to NaN.
    """
    T = np.asarray(T, dtype=np.float64)
    valid = np.ones(len(T), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    out = np.full_like(T, np.nan)
    if not valid.any():
        return out
    first = int(np.argmax(valid))
    out[valid] = se3_inverse(T[first]) @ T[valid]
    out[first] = np.eye(4)
    return out


# ---------------------------------------------------------------------------- Sequence


@dataclass
class Sequence:
    """One recorded sequence of a monocular camera on a ground vehicle (any dataset).

    Attributes:
        name: short name (e.g. "06", "2012-01-08", "2019-01-10-14-36-48").
        root: the sequence directory.
        kind: which reader produced it: "kitti", "kitti_raw", "sim", "nclt" or "oxford".
        stamps: (N,) frame times, seconds (dataset clock; KITTI/sim start at 0).
        camera: intrinsics, ``T_body_cam`` and size of the images :meth:`image` returns.
        gt_poses: (N, 4, 4) body poses T_Wb (NaN rows where ``gt_valid`` is False), or None.
        gt_valid: (N,) bool, which frames have ground truth (None when there is none).
        wheel: wheel odometry (speed, yaw rate) on the frame clock, or None.
        imu: gyro (yaw rate) on the frame clock, or None.
        image_paths: (N,) image files, in frame order.
        depth_paths: (N,) depth maps (uint16 millimetres), or None.
        preprocess: the crop/resize applied by :meth:`image` (already folded into ``camera``).
        extras: reader-specific additional data (e.g. NCLT's odometry covariance, Oxford VO).
        notes: human-readable remarks from the reader (assumptions it made, warnings).
    """

    name: str
    root: Path
    kind: str
    stamps: np.ndarray
    camera: Camera
    image_paths: list[Path]
    gt_poses: np.ndarray | None = None
    gt_valid: np.ndarray | None = None
    wheel: WheelLog | None = None
    imu: ImuLog | None = None
    depth_paths: list[Path] | None = None
    preprocess: Preprocess = field(default_factory=Preprocess)
    extras: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    raw_loader: Callable[[Path], np.ndarray] = read_image_rgb

    def __post_init__(self):
        self.root = Path(self.root)
        self.stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        n = len(self.stamps)
        if len(self.image_paths) != n:
            raise ValueError(f"{self.root}: {len(self.image_paths)} images for {n} timestamps")
        if n and np.any(np.diff(self.stamps) <= 0):
            raise ValueError(f"{self.root}: frame timestamps are not strictly increasing")
        if self.gt_poses is not None:
            self.gt_poses = np.asarray(self.gt_poses, dtype=np.float64)
            if self.gt_poses.shape != (n, 4, 4):
                raise ValueError(f"{self.root}: gt_poses has shape {self.gt_poses.shape}, expected ({n}, 4, 4)")
            if self.gt_valid is None:
                self.gt_valid = np.all(np.isfinite(self.gt_poses), axis=(1, 2))
            self.gt_valid = np.asarray(self.gt_valid, dtype=bool)
        if self.depth_paths is not None and len(self.depth_paths) != n:
            raise ValueError(f"{self.root}: {len(self.depth_paths)} depth maps for {n} frames")

    def __len__(self) -> int:
        return len(self.stamps)

    def __repr__(self) -> str:
        gt = "no GT" if self.gt_poses is None else f"GT {int(self.gt_valid.sum())}/{len(self)}"
        c = self.camera
        return f"Sequence({self.kind} {self.name!r}, {len(self)} frames, {c.width}x{c.height}, {gt}, root={self.root})"

    # -- frames

    def image_path(self, k: int) -> Path:
        """Path of frame k's image file."""
        return self.image_paths[self._index(k)]

    def image(self, k: int) -> np.ndarray:
        """Frame k as (H, W, 3) uint8 RGB, preprocessed to match ``camera``.

        Raises InputFileError naming the file when it is missing or unreadable.
        """
        path = self.image_path(k)
        img = self.raw_loader(path)
        img = self.preprocess.apply(img)
        if img.shape[:2] != (self.camera.height, self.camera.width):
            raise InputFileError(
                path,
                f"image is {img.shape[1]}x{img.shape[0]} after preprocessing, "
                f"the sequence's camera is {self.camera.width}x{self.camera.height}",
            )
        return img

    def depth(self, k: int) -> np.ndarray | None:
        """Frame k's depth (H, W) float32 metres (NaN where unknown), or None without depth maps.

        Depth maps are uint16 millimetres (0 = no depth) at the native image size; the
        preprocessing crop/resize is applied (nearest-neighbour resize).
        """
        if self.depth_paths is None:
            return None
        path = self.depth_paths[self._index(k)]
        if not path.is_file():
            raise InputFileError(path, "depth map is missing")
        d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if d is None or d.ndim != 2 or d.dtype != np.uint16:
            raise InputFileError(path, "depth map is not a single-channel uint16 PNG")
        if self.preprocess.crop is not None:
            left, top, width, height = self.preprocess.crop
            d = d[top : top + height, left : left + width]
        if self.preprocess.resize is not None:
            d = cv2.resize(d, self.preprocess.resize, interpolation=cv2.INTER_NEAREST)
        out = d.astype(np.float32) / 1000.0
        out[d == 0] = np.nan
        return out

    def _index(self, k: int) -> int:
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range for a sequence of {n} frames ({self.root})")
        return k % n

    # -- ground truth

    @property
    def gt_se2(self) -> np.ndarray | None:
        """(N, 3, 3) SE(2) ground-truth body poses on the ground plane (NaN rows where invalid)."""
        if self.gt_poses is None:
            return None
        out = np.full((len(self), 3, 3), np.nan)
        out[self.gt_valid] = se3_to_se2(self.gt_poses[self.gt_valid])
        return out

    def gt_trajectory(self, se2: bool = True) -> Trajectory | None:
        """Ground truth of the frames that have it, as a Trajectory (frame_ids = frame indices)."""
        if self.gt_poses is None:
            return None
        ids = np.nonzero(self.gt_valid)[0]
        poses = self.gt_se2[ids] if se2 else self.gt_poses[ids]
        return Trajectory(self.stamps[ids], poses, ids)

    def subset(self, index: _Seq[int] | np.ndarray | slice) -> Sequence:
        """A new Sequence of some frames (e.g. ``seq.subset(slice(0, None, 2))``).

        Ground truth keeps its world frame (it is not re-based). ``extras`` (the reader's own
        data, e.g. a KITTI raw drive's OXTS packets and its per-frame camera poses) are copied as
        they are, not re-indexed: arrays in them keep one row per frame of the whole sequence.
        """
        ids = np.arange(len(self))[index]
        return Sequence(
            name=self.name,
            root=self.root,
            kind=self.kind,
            stamps=self.stamps[ids],
            camera=self.camera,
            image_paths=[self.image_paths[i] for i in ids],
            gt_poses=None if self.gt_poses is None else self.gt_poses[ids],
            gt_valid=None if self.gt_valid is None else self.gt_valid[ids],
            wheel=self.wheel,
            imu=self.imu,
            depth_paths=None if self.depth_paths is None else [self.depth_paths[i] for i in ids],
            preprocess=self.preprocess,
            extras=dict(self.extras),
            notes=list(self.notes),
            raw_loader=self.raw_loader,
        )
