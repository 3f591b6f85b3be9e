"""A tiny ray-cast scene for front-end tests: textured ground, two side walls, a far wall.

Used while the project simulator (bevfg.sim) has no renderer; frames are exact pinhole
renders of a known scene from known body poses, so relative motion is known exactly.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter

from bevfg.geometry import T_BODY_CAM_FORWARD, se2_to_se3
from bevfg.types import Camera

TEXELS_PER_M = 20.0  # texture resolution on every surface


def test_camera(width: int = 512, height: int = 192, f: float = 256.0, T_body_cam=T_BODY_CAM_FORWARD) -> Camera:
    """A level forward camera 1.65 m above the ground (KITTI-like field of view)."""
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(K, np.asarray(T_body_cam, dtype=np.float64), width, height)


def texture(seed: int = 0, size: int = 1024) -> np.ndarray:
    """(size, size) float32 blob texture in [0, 255] (features from ~0.1 to ~1 m at 20 texels/m)."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((size, size), np.float32)
    for sigma, amp in ((1.5, 0.6), (4.0, 1.0), (12.0, 0.8)):
        n = rng.standard_normal((size, size)).astype(np.float32)
        b = gaussian_filter(n, sigma, mode="wrap")
        tex += amp * b / b.std()
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return (255.0 * tex).astype(np.float32)


def render(
    camera: Camera,
    T_wb: np.ndarray,
    tex: np.ndarray,
    walls: float | None = 9.0,
    far: float | None = 60.0,
    supersample: int = 2,
) -> np.ndarray:
    """Render the scene from body pose ``T_wb`` (3x3 SE(2) or 4x4) -> (H, W, 3) uint8 RGB.

    Ground z = 0 textured by (x, y); walls at y = ±``walls`` textured by (x, z); a wall at
    x = ``far`` textured by (y, z). None removes a wall.
    """
    T_wb = np.asarray(T_wb, dtype=np.float64)
    if T_wb.shape == (3, 3):
        T_wb = se2_to_se3(T_wb)
    T_wc = T_wb @ camera.T_body_cam
    s = supersample
    W, H = camera.width * s, camera.height * s
    u, v = np.meshgrid((np.arange(W) + 0.5) / s - 0.5, (np.arange(H) + 0.5) / s - 0.5)
    rays_c = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1) @ np.linalg.inv(camera.K).T
    d = rays_c @ T_wc[:3, :3].T  # (N, 3) world directions
    o = T_wc[:3, 3]
    t_best = np.full(len(d), np.inf)
    tu = np.zeros(len(d))
    tv = np.zeros(len(d))
    planes = [(2, 0.0, (0, 1))]  # (axis, value, texture axes)
    if walls is not None:
        planes += [(1, walls, (0, 2)), (1, -walls, (0, 2))]
    if far is not None:
        planes += [(0, far, (1, 2))]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, value, (a, b) in planes:
            t = (value - o[axis]) / d[:, axis]
            hit = (t > 1e-6) & (t < t_best)
            p = o[None, :] + t[:, None] * d
            t_best = np.where(hit, t, t_best)
            tu = np.where(hit, p[:, a] + 7.3 * axis, tu)  # offset per plane: walls do not repeat the ground
            tv = np.where(hit, p[:, b] + 3.1 * axis, tv)
    sky = ~np.isfinite(t_best)
    n = tex.shape[0]
    mx = np.mod(tu * TEXELS_PER_M, n).astype(np.float32).reshape(H, W)
    my = np.mod(tv * TEXELS_PER_M, n).astype(np.float32).reshape(H, W)
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    img[sky.reshape(H, W)] = 200.0
    img = cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    img = np.clip(img, 0, 255).astype(np.uint8)
    return np.repeat(img[:, :, None], 3, axis=2)
