"""The body frame's ground plane seen by a camera: the metric BEV grid and ground homographies.

The ground is the plane z = 0 of the body frame (the body origin lies on the ground below the
camera). :func:`ground_homography` maps body ground points (x, y, 1) to image pixels through
the intrinsics K and the mounting ``T_body_cam``; a :class:`BevGrid` rasters the ground (forward
up, left left) and :func:`bev_homography` maps its pixels to the image, for ``cv2.warpPerspective``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.errors import BevfgError
from bevfg.geometry import se3_inverse
from bevfg.types import Camera

__all__ = [
    "BevGrid",
    "bev_homography",
    "ground_homography",
    "ground_point_variance",
    "image_to_ground",
    "transform_h",
]


@dataclass(frozen=True)
class BevGrid:
    """A metric BEV raster of the body frame's ground plane.

    Pixel (u, v) (OpenCV convention: integer coordinates at pixel centres, u = column,
    v = row) covers the body point ``x = x_max - (v + 0.5) res``, ``y = y_max - (u + 0.5) res``:
    forward is up, left is left, as seen from above.

    Attributes:
        res: metres per pixel.
        x_min, x_max: forward extent, metres.
        y_min, y_max: lateral extent (left positive), metres.
    """

    res: float = 0.05
    x_min: float = 3.0
    x_max: float = 25.0
    y_min: float = -10.0
    y_max: float = 10.0

    def __post_init__(self):
        if not self.res > 0:
            raise BevfgError(f"BEV resolution must be > 0, got {self.res}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise BevfgError(f"empty BEV extent x {self.x_min}..{self.x_max}, y {self.y_min}..{self.y_max}")
        if self.x_min <= 0:
            raise BevfgError(f"BEV x_min must be > 0 (ahead of the body origin), got {self.x_min}")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the raster."""
        return round((self.x_max - self.x_min) / self.res), round((self.y_max - self.y_min) / self.res)

    @property
    def A_body_px(self) -> np.ndarray:
        """(3, 3) affine map of homogeneous BEV pixels (u, v, 1) to body ground points (x, y, 1)."""
        r = self.res
        return np.array([[0.0, -r, self.x_max - 0.5 * r], [-r, 0.0, self.y_max - 0.5 * r], [0.0, 0.0, 1.0]])

    def to_body(self, px: np.ndarray) -> np.ndarray:
        """BEV pixels (N, 2) as (u, v) -> body ground points (N, 2) as (x, y), metres."""
        px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        x = self.x_max - (px[:, 1] + 0.5) * self.res
        y = self.y_max - (px[:, 0] + 0.5) * self.res
        return np.stack([x, y], axis=1)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Body ground points (N, 2) as (x, y) metres -> BEV pixels (N, 2) as (u, v)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (self.y_max - xy[:, 1]) / self.res - 0.5
        v = (self.x_max - xy[:, 0]) / self.res - 0.5
        return np.stack([u, v], axis=1)


def ground_homography(camera: Camera) -> np.ndarray:
    """Homography (3, 3) taking body ground points (x, y, 1) (z = 0) to image pixels.

    ``pixel ~ K [r1 r2 t] (x, y, 1)`` with ``[R | t] = T_cam_body`` and r1, r2 its first two
    columns. Raises BevfgError when the camera cannot see the ground plane (singular map).
    """
    T_cam_body = se3_inverse(np.asarray(camera.T_body_cam, dtype=np.float64))
    M = np.column_stack([T_cam_body[:3, 0], T_cam_body[:3, 1], T_cam_body[:3, 3]])
    H = np.asarray(camera.K, dtype=np.float64) @ M
    if abs(np.linalg.det(H)) < 1e-9 * max(1.0, np.abs(H).max() ** 3):
        raise BevfgError("the camera centre lies on the ground plane (z = 0 of the body): no ground homography")
    return H


def bev_homography(camera: Camera, grid: BevGrid) -> np.ndarray:
    """Homography (3, 3) taking BEV pixels (u, v, 1) to image pixels, for ``cv2.WARP_INVERSE_MAP``."""
    return ground_homography(camera) @ grid.A_body_px


def ground_point_variance(H_img_ground: np.ndarray, xy: np.ndarray, sigma_px: float) -> np.ndarray:
    """Isotropic variance (N,) in m² of ground points located with ``sigma_px`` image noise.

    The image-to-ground Jacobian at each point is the inverse of the homography's 2x2
    Jacobian ``(H[:2, :2] - p H[2, :2]) / w`` (p the pixel, w the homogeneous scale); the
    returned variance is ``sigma_px² trace(J Jᵀ) / 2`` (the mean over the two axes), which
    grows as x⁴ / (f h)² along the viewing direction far ahead.

    Args:
        H_img_ground: (3, 3) from :func:`ground_homography`.
        xy: (N, 2) body ground points, metres.
        sigma_px: image-space localisation noise, pixels.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    g = np.column_stack([xy, np.ones(len(xy))])
    h = g @ H_img_ground.T  # (N, 3)
    w = h[:, 2:3]
    p = h[:, :2] / w
    J_img_g = (H_img_ground[None, :2, :2] - p[:, :, None] * H_img_ground[None, 2:3, :2]) / w[:, :, None]  # (N, 2, 2)
    det = J_img_g[:, 0, 0] * J_img_g[:, 1, 1] - J_img_g[:, 0, 1] * J_img_g[:, 1, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    # trace(inv(J) inv(J)^T) = |J|_F^2 / det^2 for 2x2 J.
    frob = np.sum(J_img_g**2, axis=(1, 2))
    return sigma_px**2 * frob / det**2 / 2.0


def image_to_ground(H_img_ground: np.ndarray, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels (N, 2) -> body ground points (N, 2) through the ground homography.

    Returns (xy (N, 2) metres, valid (N,) bool: the pixel's ray meets the ground ahead).
    """
    pix = np.asarray(pix, dtype=np.float64).reshape(-1, 2)
    g = np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(H_img_ground).T
    valid = g[:, 2] > 1e-9
    w = np.where(valid, g[:, 2], 1.0)
    return g[:, :2] / w[:, None], valid


def transform_h(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a homography (3, 3) to points (N, 2) -> (N, 2)."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    h = np.column_stack([pts, np.ones(len(pts))]) @ np.asarray(H, dtype=np.float64).T
    return h[:, :2] / h[:, 2:3]
