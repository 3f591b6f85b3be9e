"""Image input shared by the feature-based front ends."""

from __future__ import annotations

import cv2
import numpy as np

from bevfg.errors import BevfgError

__all__ = ["gray_uint8"]


def gray_uint8(image: np.ndarray, who: str) -> np.ndarray:
    """(H, W, 3) RGB or (H, W) grey image -> contiguous (H, W) uint8 grey image.

    ``who`` names the front end in the error for any other shape.
    """
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(image, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
    if image.ndim == 2:
        return np.ascontiguousarray(image, dtype=np.uint8)
    raise BevfgError(f"{who}: expected an (H, W, 3) RGB image, got shape {image.shape}")
