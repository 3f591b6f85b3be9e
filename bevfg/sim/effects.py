"""Camera effects of one sequence: exposure, gamma, white balance, vignetting, sensor noise, motion
blur over the shutter time and JPEG compression, drawn per sequence from the seed.

Every value is drawn whether or not its switch is on (so turning one effect off leaves the others'
values as they were); a switch that is off gives the value of the plain look (no effects).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bevfg.sim.config import EffectsConfig, RenderConfig

#: Luminance weights of a mono sensor's grey value (ITU-R BT.601), R, G, B.
GREY_WEIGHTS = np.array([0.299, 0.587, 0.114], dtype=np.float32)
_MAX_TAPS = 6  # samples along a blur streak (longer streaks are sampled sparser)


@dataclass(frozen=True)
class Effects:
    """The camera effects of one sequence, as applied (switches resolved)."""

    exposure: float  # factor on the light before the tone curve (1 = none)
    gamma: float  # factor on the display exponent 1/2.2 (1 = none)
    wb_gain: tuple[float, float, float]  # linear R, G, B gains (G = 1; all 1 = none)
    vignetting: float  # brightness loss at the corners, fraction
    noise: float  # sensor noise std, fraction of full scale
    shutter_s: float  # shutter time, seconds (0 = no motion blur)
    blur_max_px: float  # longest blur streak, pixels
    jpeg_quality: int  # 0 = no JPEG compression

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def make_effects(cfg: EffectsConfig, render: RenderConfig, rng: np.random.Generator) -> Effects:
    """Draw one sequence's effects (always the same draws, whatever the switches)."""
    ev = float(rng.uniform(*cfg.exposure_ev))
    gamma = float(rng.uniform(*cfg.gamma))
    r, b = (float(g) for g in rng.uniform(*cfg.wb_gain, size=2))
    vig = float(rng.uniform(*cfg.vignetting_range))
    noise = float(rng.uniform(*cfg.noise_range))
    shutter = float(rng.uniform(*cfg.shutter_ms)) / 1000.0
    quality = int(rng.integers(cfg.jpeg_quality[0], cfg.jpeg_quality[1] + 1))
    on = cfg.enabled
    return Effects(
        exposure=2.0**ev if on and cfg.exposure else 1.0,
        gamma=gamma if on and cfg.exposure else 1.0,
        wb_gain=(r, 1.0, b) if on and cfg.white_balance else (1.0, 1.0, 1.0),
        vignetting=vig if on and cfg.vignetting else float(render.vignetting),
        noise=noise if on and cfg.noise else float(render.sensor_noise),
        shutter_s=shutter if on and cfg.motion_blur else 0.0,
        blur_max_px=float(cfg.blur_max_px),
        jpeg_quality=quality if on and cfg.jpeg else 0,
    )


def blur_flow(
    depth: np.ndarray, dirs_cam: np.ndarray, K: np.ndarray, T_open_cur: np.ndarray, max_px: float
) -> np.ndarray:
    """Image motion (N, 2) float32, pixels, of every pixel over the shutter time: where its scene
    point was at the shutter's opening minus where it is now.

    depth: (N,) depth along the camera z axis, metres (inf = sky: taken 10 km away); dirs_cam: (N, 3)
    camera rays with z = 1 of the same pixels; K: (3, 3); T_open_cur: (4, 4) the current camera pose
    in the camera frame at the opening. Streaks are clipped to ``max_px``.
    """
    z = np.where(np.isfinite(depth), depth, np.float32(1e4)).astype(np.float32)
    R, t = T_open_cur[:3, :3].astype(np.float32), T_open_cur[:3, 3].astype(np.float32)
    fx, fy, cx, cy, sk = (np.float32(K[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2), (0, 1)))
    X = [dirs_cam[:, a] * z for a in range(3)]  # camera-frame points, channel by channel (no slow matmuls)
    Xo = [X[0] * R[a, 0] + X[1] * R[a, 1] + X[2] * R[a, 2] + t[a] for a in range(3)]
    behind = Xo[2] <= 0.05
    zo = np.maximum(Xo[2], np.float32(0.05))
    flow = np.empty((len(z), 2), dtype=np.float32)
    # the rays have z = 1, so the current pixel is K @ dirs_cam
    flow[:, 0] = (fx * Xo[0] + sk * Xo[1]) / zo + cx - (fx * dirs_cam[:, 0] + sk * dirs_cam[:, 1] + cx)
    flow[:, 1] = fy * Xo[1] / zo + cy - (fy * dirs_cam[:, 1] + cy)
    flow[behind] = 0.0
    n = np.hypot(flow[:, 0], flow[:, 1])
    scale = np.minimum(np.float32(1.0), np.float32(max_px) / np.maximum(n, np.float32(1e-6)))
    flow *= scale[:, None]
    return flow


def motion_blur(img: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Average of ``img`` (H, W, C) float32 sampled along each pixel's streak ``flow`` (H*W, 2), pixels:
    one tap per pixel of the longest streak (at least 2, at most ``_MAX_TAPS``), bilinear, borders
    replicated."""
    H, W = img.shape[:2]
    longest = float(np.max(np.hypot(flow[:, 0], flow[:, 1]))) if len(flow) else 0.0
    if longest < 0.25:
        return img
    taps = int(np.clip(np.ceil(longest) + 1, 2, _MAX_TAPS))
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    fu, fv = flow[:, 0].reshape(H, W), flow[:, 1].reshape(H, W)
    acc = img.copy()
    for k in range(1, taps):
        a = np.float32(k / (taps - 1))
        tap = cv2.remap(img, u + a * fu, v + a * fv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        acc += tap.reshape(img.shape)
    acc *= np.float32(1.0 / taps)
    return acc


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """``img`` (H, W) grey or (H, W, 3) RGB uint8 after JPEG encoding at ``quality`` and decoding."""
    bgr = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if img.ndim == 2 else cv2.IMREAD_COLOR)
    return out if img.ndim == 2 else cv2.cvtColor(out, cv2.COLOR_BGR2RGB)


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, a: float) -> np.ndarray:
    """The pose (4, 4) a fraction ``a`` of the way from T0 to T1 (4, 4): translation linear, rotation
    along the geodesic (``a`` outside [0, 1] extrapolates)."""
    dR = T0[:3, :3].T @ T1[:3, :3]
    w, _ = cv2.Rodrigues(dR)
    R, _ = cv2.Rodrigues(w * a)
    T = np.eye(4)
    T[:3, :3] = T0[:3, :3] @ R
    T[:3, 3] = T0[:3, 3] + a * (T1[:3, 3] - T0[:3, 3])
    return T
