"""Frames of training sequences, resized to the network's input, with photometric jitter.

Every sequence comes through :func:`bevfg.data.open_sequence` (simulator output, KITTI,
NCLT, Oxford), so training reads all of them the same way. Images are resized (not
cropped) to the network's input size and the intrinsics adjusted with
:meth:`bevfg.types.Camera.resized`; resized frames are cached in memory as uint8.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from bevfg.errors import ConfigError
from bevfg.geometry import euler_zyx, zyx_angles
from bevfg.types import Camera
from network.inference import crop_rows, input_camera, input_size, preprocess


def open_training_sequences(specs, where: str, need_gt: bool = True) -> list:
    """Open every sequence named by ``specs``; all need ground truth unless ``need_gt`` is False.

    Each spec is a sequence directory, a dataset root (all its sequences), or a glob
    pattern of either (``data/sim/sequences/1?``).
    """
    import glob

    from bevfg.data import list_sequences, open_sequence

    seqs = []
    for spec in specs:
        matches = sorted(glob.glob(str(spec))) if glob.has_magic(str(spec)) else [str(spec)]
        if not matches or not Path(matches[0]).exists():
            raise ConfigError(f"{where}: {spec} does not exist (render it first, e.g. 'bevfg sim --preset train')")
        dirs = [d for m in matches for d in list_sequences(Path(m))]
        if not dirs:
            raise ConfigError(f"{where}: no sequences found under {spec}")
        for d in dirs:
            seq = open_sequence(d)
            if need_gt and seq.gt_se2 is None:
                raise ConfigError(f"{where}: sequence {d} has no ground-truth poses; training needs them")
            seqs.append(seq)
    return seqs


def same_camera(a: Camera, b: Camera, rtol: float = 1e-3) -> bool:
    return (
        a.width == b.width
        and a.height == b.height
        and np.allclose(a.K, b.K, rtol=rtol, atol=1e-3)
        and np.allclose(a.T_body_cam, b.T_body_cam, atol=1e-4)
    )


def to_tensor(images: np.ndarray, device) -> torch.Tensor:
    """(B, H, W, 3) uint8 or float [0, 1] -> (B, 3, H, W) float32 tensor in [0, 1]."""
    x = torch.from_numpy(np.ascontiguousarray(images))
    x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    return x.permute(0, 3, 1, 2).contiguous().to(device)


def jitter_draws(rng: np.random.Generator, shape: tuple) -> tuple:
    """The random draws of one :func:`photometric_jitter` of an image of ``shape`` (H, W, 3), in its order:
    gamma, contrast, brightness, white balance (3,), noise (H, W, 3)."""
    gamma, contrast, brightness = rng.uniform(0.8, 1.25), rng.uniform(0.75, 1.3), rng.uniform(0.7, 1.3)
    white = rng.uniform(0.9, 1.1, size=3).astype(np.float32)
    noise = rng.normal(0.0, rng.uniform(0.0, 0.02), size=shape).astype(np.float32)
    return gamma, contrast, brightness, white, noise


def photometric_jitter(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, gamma and sensor noise on an (H, W, 3) uint8 image -> float [0, 1]."""
    gamma, contrast, brightness, white, noise = jitter_draws(rng, img.shape)
    x = (img.astype(np.float32) / 255.0) ** gamma
    mean = x.mean()
    x = (x - mean) * contrast + mean * brightness
    return np.clip(x * white + noise, 0.0, 1.0)  # white balance, sensor noise


def frame_attitude(seq, frames) -> np.ndarray:
    """Body pitch and roll (M, 2), radians, of frames (M,) from the ground-truth SE(3) poses.

    ``R_wb = Rz(yaw) Ry(pitch) Rx(roll)`` (the simulator's order), so the bottom row gives
    them without the yaw. They are relative to the ground-truth world's horizontal: for the
    simulator's flat worlds the ground plane (the reader levels the poses on it:
    ``bevfg.geometry.ground_plane_frame``), as the network's levelled lift assumes; for
    other datasets, whatever their world frame is (KITTI's: the first camera pose).
    """
    if seq.gt_poses is None:
        raise ConfigError(f"{seq.root}: no ground-truth poses, so no per-frame attitude (network attitude: given)")
    R = np.asarray(seq.gt_poses)[np.asarray(frames, dtype=np.int64), :3, :3]
    if not np.isfinite(R).all():
        raise ConfigError(f"{seq.root}: some of the frames asked for have no valid ground-truth pose (attitude)")
    roll, pitch, _ = zyx_angles(R)
    return np.stack([pitch, roll], axis=1)


def gyro_attitude(seq, frames, tau_s: float = 2.0, seed: int | None = None) -> np.ndarray:
    """Pitch and roll (M, 2) of frames (M,) integrated from a simulated 3-axis gyro.

    The body rates of the simulator's 100 Hz ground truth (``gt_motion.csv``: roll, pitch,
    yaw), read by the simulator's gyro model (:func:`bevfg.sim.sensors.simulate_gyro`, its
    default noise and bias; ``seed`` None: one from the sequence's name), integrated with a
    leak of ``tau_s`` seconds (:func:`bevfg.attitude.pitch_roll_from_gyro`), at the frames' times.
    """
    import zlib

    from bevfg.attitude import body_rates, frame_attitude_from_imu
    from bevfg.sim.config import SensorConfig
    from bevfg.sim.sensors import simulate_gyro
    from bevfg.types import ImuLog

    path = Path(seq.root) / "gt_motion.csv"
    if not path.is_file():
        raise ConfigError(f"{path}: missing; the gyro attitude is drawn from the simulator's 100 Hz ground truth")
    gt = np.genfromtxt(path, delimiter=",", names=True)
    t = gt["t"]
    w = simulate_gyro(t, body_rates(t, euler_zyx(gt["roll"], gt["pitch"], gt["yaw"])), SensorConfig(),
                      np.random.default_rng(zlib.crc32(str(seq.name).encode()) if seed is None else seed))  # fmt: skip
    ts = np.asarray(seq.stamps)[np.asarray(frames, dtype=np.int64)]
    return frame_attitude_from_imu(
        ImuLog(t, w[:, 2], w[:, 0], w[:, 1]), ts, tau_s=tau_s, bias_window_s=None, source=str(path)
    )


def imu_attitude(seq, frames) -> np.ndarray:
    """Pitch and roll (M, 2) of frames (M,) from the sequence's own three-axis IMU log, as ``bevfg run``."""
    from bevfg.attitude import frame_attitude_from_imu

    if seq.imu is None:
        raise ConfigError(f"{seq.root}: no IMU log, so no gyro attitude")
    ts = np.asarray(seq.stamps)[np.asarray(frames, dtype=np.int64)]
    return frame_attitude_from_imu(seq.imu, ts, source=f"{seq.root}: its IMU log")


#: Where a frame's pitch and roll come from (name -> ``f(seq, frames) -> (M, 2)``), for the study,
#: validation and calibration of levelled models.
ATTITUDE_SOURCES = {"true": frame_attitude, "gyro": gyro_attitude, "imu": imu_attitude}


class FrameStore:
    """Resized frames of a list of sequences, each as the model's camera sees it.

    Args:
        seqs: bevfg.data.Sequence objects.
        net_cfg: the NetworkConfig (gives the input size).
        augment: apply :func:`photometric_jitter` in :meth:`batch` when a seed is given.
        camera: the camera the model is built for (default: the first sequence's, resized).

    A sequence whose camera (at the network input) is the model's within rounding is resized
    as it is; one whose camera differs only by its intrinsics and rotation (the same camera
    centre, :data:`network.warp.CENTRE_TOL_M`) is warped into the model's camera by the exact
    homography ``K_model R K_seq^-1`` (:func:`network.warp.warp_to_camera`); any other camera
    is refused. Pair targets are body-frame motions, which no camera change touches.
    """

    def __init__(self, seqs, net_cfg, augment: bool = False, seed: int = 0, camera: Camera | None = None):
        from network.warp import camera_homography

        if not seqs:
            raise ConfigError("no sequences to train on")
        self.seqs = seqs
        self.size = input_size(net_cfg)
        self.augment = augment
        self.seed = seed
        self.crop_top = float(net_cfg.crop_top)
        cams = [input_camera(s.camera, net_cfg) for s in seqs]
        self.camera = camera or cams[0]
        #: per sequence: None (resized as it is) or its native camera, warped into the model's
        self.warped: list[Camera | None] = []
        for s, c in zip(seqs, cams, strict=True):
            if same_camera(c, self.camera):
                self.warped.append(None)
                continue
            camera_homography(c, self.camera, where=str(s.root))  # refuses another camera centre
            self.warped.append(s.camera)
        self._cache: dict[tuple[int, int], np.ndarray] = {}
        self._depth_cache: dict[tuple[int, int], np.ndarray] = {}
        self.net_cfg = net_cfg

    def frame(self, seq: int, k: int) -> np.ndarray:
        """Frame ``k`` of sequence ``seq`` as the model's camera sees it: (H, W, 3) uint8 at the input size."""
        from network.warp import warp_to_camera

        key = (int(seq), int(k))
        img = self._cache.get(key)
        if img is None:
            native = self.warped[key[0]]
            if native is None:
                img = preprocess(self.seqs[seq].image(k), self.size, self.crop_top)
            else:
                img = warp_to_camera(self.seqs[seq].image(k), native, self.camera, f"{self.seqs[seq].root} frame {k}")
            self._cache[key] = img
        return img

    def require_depth(self) -> None:
        """Raise a ConfigError naming the first sequence without depth maps (depth supervision needs them)."""
        for s, warped in zip(self.seqs, self.warped, strict=True):
            if warped is not None:
                raise ConfigError(
                    f"optim.depth_weight > 0: {s.root} is warped into the model's camera, and its depth maps are "
                    "not; train depth supervision on sequences of the model's own camera"
                )
            if getattr(s, "depth_paths", None) is None:
                raise ConfigError(
                    f"optim.depth_weight > 0 needs depth maps, and {s.root} has none (depth_2/); render the "
                    f"simulator's sequences with 'depth=true' (bevfg sim --preset train --out DIR depth=true)"
                )

    def depth_targets(self, seq: int, k: int) -> np.ndarray:
        """(Hf, Wf) int64 depth-bin classes of frame k (-1 = none), :func:`network.losses.depth_bin_targets`."""
        from network.losses import depth_bin_targets

        key = (int(seq), int(k))
        t = self._depth_cache.get(key)
        if t is None:
            d = self.seqs[seq].depth(k)
            if d is None:
                raise ConfigError(f"{self.seqs[seq].root}: frame {k} has no depth map")
            Hf, Wf = self.net_cfg.feature_size
            d = d[crop_rows(self.crop_top, d.shape[0]) :]  # the rows the network sees
            # The map covers the image (resized to the input): bring it to a whole multiple of the
            # feature map's size.
            H, W = Hf * max(1, d.shape[0] // Hf), Wf * max(1, d.shape[1] // Wf)
            if d.shape != (H, W):
                d = cv2.resize(np.nan_to_num(d, nan=0.0), (W, H), interpolation=cv2.INTER_NEAREST)
            t = depth_bin_targets(d, self.net_cfg.depth_values(), (Hf, Wf)).astype(np.int16)
            self._depth_cache[key] = t
        return t

    def depth_batch(self, rows: np.ndarray, device) -> torch.Tensor:
        """Depth targets of pairs (B, 3) rows (seq, i, j) -> (2B, Hf, Wf) int64, frames i then j."""
        t = [self.depth_targets(s, i) for s, i, _ in rows] + [self.depth_targets(s, j) for s, _, j in rows]
        return torch.from_numpy(np.stack(t).astype(np.int64)).to(device)

    def attitude_batch(self, rows: np.ndarray, device, source: str = "true") -> torch.Tensor:
        """Pitch, roll of pairs (B, 3) rows (seq, i, j) -> (2B, 2) float32, frames i then j.

        ``source``: "true" (ground truth, :func:`frame_attitude`), "imu" (integrated from the
        sequence's own three-axis IMU log as ``bevfg run`` does,
        :func:`bevfg.attitude.frame_attitude_from_imu`) or "gyro" (from a simulated three-axis
        gyro, :func:`gyro_attitude`); the last two are computed once per sequence.
        """
        if source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude source must be one of {', '.join(ATTITUDE_SOURCES)}, got {source!r}")
        if source == "true":
            of = lambda s, k: frame_attitude(self.seqs[s], [k])[0]  # noqa: E731
        else:
            cache = self.__dict__.setdefault(f"_{source}_attitude", {})

            def of(s, k):
                if s not in cache:
                    cache[s] = ATTITUDE_SOURCES[source](self.seqs[s], np.arange(len(self.seqs[s])))
                return cache[s][k]

        att = [of(s, i) for s, i, _ in rows] + [of(s, j) for s, _, j in rows]
        return torch.as_tensor(np.stack(att), dtype=torch.float32, device=device)

    def batch(self, rows: np.ndarray, augment_seed, device, index=None, size=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Images of pairs (B, 3) rows (seq, i, j) -> two (B, 3, H, W) tensors.

        The jitter of a batch of ``size`` pairs (default B) comes from one generator seeded by
        ``augment_seed``, drawn for every pair's frame i, then every pair's frame j; ``rows`` are
        the pairs at positions ``index`` (B,) (default 0..B-1) of that batch. A rank holding a
        shard of a batch jitters its pairs exactly as one process holding the whole batch does.
        """
        a = np.stack([self.frame(s, i) for s, i, _ in rows])
        b = np.stack([self.frame(s, j) for s, _, j in rows])
        if self.augment and augment_seed is not None:
            seed = augment_seed if isinstance(augment_seed, tuple | list) else (augment_seed,)
            rng = np.random.default_rng([self.seed, *[int(v) for v in seed]])
            index = list(range(len(rows))) if index is None else [int(k) for k in index]
            a, b = (self._jitter(x, rng, index, len(rows) if size is None else size) for x in (a, b))
        return to_tensor(a, device), to_tensor(b, device)

    @staticmethod
    def _jitter(images: np.ndarray, rng: np.random.Generator, index: list[int], size: int) -> np.ndarray:
        """Jitter ``images`` (B, H, W, 3), the batch's positions ``index``; the other positions' draws skipped."""
        out = dict.fromkeys(index)
        for pos in range(size):
            if pos in out:
                out[pos] = photometric_jitter(images[index.index(pos)], rng)
            else:
                jitter_draws(rng, images.shape[1:])
        return np.stack([out[k] for k in index])
