"""Frames of one camera brought into another camera that shares its centre (a pure rotation + intrinsics).

Two pinhole cameras at the same centre see the same rays: a pixel ``p_s`` of the source
camera and the pixel ``p_d`` of the destination camera that sees the same ray satisfy
``p_d ~ K_d R K_s^-1 p_s`` with ``R = R_body_d^T R_body_s`` (source camera axes in the
destination camera's). The map is exact for every scene point (no parallax), so a frame of
a sequence recorded with another camera, mounted at the same place but pitched, rolled or
zoomed differently, becomes the frame the model's camera would have taken — up to the parts
of the destination view the source never saw (filled by repeating the nearest edge pixel)
and resampling blur. Cameras at different centres see different rays: refused.
"""

from __future__ import annotations

import cv2
import numpy as np

from bevfg.errors import BevfgError
from bevfg.types import Camera

__all__ = ["CENTRE_TOL_M", "camera_homography", "warp_to_camera"]

#: How far apart (metres, in the body frame) two camera centres may be for the rotation-only map.
CENTRE_TOL_M = 0.05


def camera_homography(src: Camera, dst: Camera, centre_tol_m: float = CENTRE_TOL_M, where: str = "") -> np.ndarray:
    """The homography H (3, 3) taking pixels of ``src`` to pixels of ``dst``: ``K_dst R K_src^-1``.

    Raises BevfgError (naming ``where``) when the two camera centres are more than
    ``centre_tol_m`` apart: then the map depends on each point's depth and no image warp is exact.
    """
    Ts, Td = np.asarray(src.T_body_cam, dtype=np.float64), np.asarray(dst.T_body_cam, dtype=np.float64)
    gap = float(np.linalg.norm(Ts[:3, 3] - Td[:3, 3]))
    if gap > centre_tol_m:
        raise BevfgError(
            f"{where or 'camera'}: its camera centre is {gap:.3f} m from the model camera's "
            f"(body frame {np.round(Ts[:3, 3], 3).tolist()} vs {np.round(Td[:3, 3], 3).tolist()}); only cameras "
            f"at the same centre (within {centre_tol_m} m) differing by rotation and intrinsics can be warped "
            "into the model's camera exactly: train one camera mount per run"
        )
    R = Td[:3, :3].T @ Ts[:3, :3]
    return np.asarray(dst.K, dtype=np.float64) @ R @ np.linalg.inv(np.asarray(src.K, dtype=np.float64))


def warp_to_camera(image: np.ndarray, src: Camera, dst: Camera, where: str = "") -> np.ndarray:
    """An (H, W, 3) uint8 image of camera ``src`` (its native size) as camera ``dst`` sees it -> (dst.height,
    dst.width, 3) uint8.

    The image is first shrunk (area average, :meth:`Camera.resized`) to about the destination's
    pixel scale, so the bilinear warp does not alias; destination pixels outside the source view
    repeat the nearest edge pixel. Raises BevfgError when the camera centres differ
    (:func:`camera_homography`).
    """
    if image.shape[:2] != (src.height, src.width):
        size = f"{image.shape[1]}x{image.shape[0]}"
        raise BevfgError(f"{where or 'image'}: is {size}, its camera {src.width}x{src.height}")
    scale = min(1.0, float(dst.K[0, 0]) / float(src.K[0, 0]), float(dst.K[1, 1]) / float(src.K[1, 1]))
    if scale < 1.0:
        w, h = max(8, round(src.width * scale)), max(8, round(src.height * scale))
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        src = src.resized(w, h)
    H = camera_homography(src, dst, where=where)
    return cv2.warpPerspective(
        image, H, (dst.width, dst.height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
