"""The road region of a calibrated ground camera: where pixels meet the ground, and the lane ahead.

- :func:`ground_points`: the body-frame ground point of each pixel's ray (the calibrated plane).
- :func:`in_lane`: which ground points lie in the lane ahead, straight or bent along a turn.
- :func:`road_mask`: the image region of such a lane.
"""

from __future__ import annotations

import numpy as np

from bevfg.frontends.plane_scale import ground_normal
from bevfg.types import Camera

__all__ = ["ground_points", "in_lane", "road_mask"]


def ground_points(camera: Camera, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame (x, y) (N, 2) where the rays of pixels (N, 2) meet the calibrated ground, and (N,) bool
    for the rays that meet it (looking down)."""
    n, h = ground_normal(camera.T_body_cam)
    rays = np.c_[np.asarray(px, dtype=np.float64), np.ones(len(px))] @ np.linalg.inv(camera.K).T
    down = rays @ n
    X = rays * (h / np.where(down > 1e-9, down, np.inf))[:, None]  # on the ground plane, camera frame
    T = np.asarray(camera.T_body_cam, dtype=np.float64)
    return (X @ T[:3, :3].T + T[:3, 3])[:, :2], down > 1e-9


def in_lane(xy: np.ndarray, x_range: tuple[float, float], half_width: float, curvature: float = 0.0) -> np.ndarray:
    """(N,) bool: body-frame ground points (N, 2) within ``half_width`` of the path ahead, between
    ``x_range`` metres along it: the circle of ``curvature`` (1/m, positive to the left) tangent to
    the body's x axis at its origin, or the x axis itself when the curvature is below 1e-4 /m."""
    x, y = xy[:, 0], xy[:, 1]
    if abs(curvature) < 1e-4:
        return (x >= x_range[0]) & (x <= x_range[1]) & (np.abs(y) <= half_width)
    r = 1.0 / curvature  # signed radius: the centre is at (0, r)
    lateral = np.abs(np.hypot(x, y - r) - abs(r))
    along = abs(r) * np.arctan2(x, np.sign(r) * (r - y))  # arc length to the nearest point of the path
    return (along >= x_range[0]) & (along <= x_range[1]) & (lateral <= half_width)


def road_mask(camera: Camera, x_range: tuple[float, float], corridor_m: float, curvature: float = 0.0) -> np.ndarray:
    """(H, W) uint8, 255 where a pixel's ray meets the calibrated ground ``x_range`` ahead along the path
    of ``curvature`` (:func:`in_lane`) and within ±corridor_m of it."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    xy, down = ground_points(camera, np.c_[u.ravel(), v.ravel()])
    ok = down & in_lane(xy, x_range, corridor_m, curvature)
    return ok.reshape(camera.height, camera.width).astype(np.uint8) * 255
