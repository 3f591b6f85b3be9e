"""What running a model needs without torch: its input images and camera, the covariance gap factor,
the hash that identifies its checkpoint file.

Shared by training (:mod:`network.dataset`, :mod:`network.calibrate`) and inference
(``bevfg.frontends.network``, whose ONNX path does not import torch).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from bevfg.data.base import crop_camera
from bevfg.types import Camera


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (model cards record its first 16 digits for each file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def input_size(net_cfg) -> tuple[int, int]:
    """(width, height) of the network's input images."""
    return int(net_cfg.image_width), int(net_cfg.image_height)


def crop_rows(crop_top: float, height: int) -> int:
    """Pixel rows cut from the top of a ``height``-row source image (``crop_top``: a fraction)."""
    return round(float(crop_top) * int(height))


def input_camera(camera: Camera, net_cfg) -> Camera:
    """The camera of the network's input images: the source camera cropped (``crop_top``), then resized."""
    top = crop_rows(net_cfg.crop_top, camera.height)
    return crop_camera(camera, 0, top, camera.width, camera.height - top).resized(*input_size(net_cfg))


def preprocess(image: np.ndarray, size: tuple[int, int], crop_top: float = 0.0) -> np.ndarray:
    """Cut the top ``crop_top`` of an (H, W, 3) uint8 RGB image's rows, resize it to ``size`` = (width, height).

    As :func:`input_camera` does to its camera.
    """
    top = crop_rows(crop_top, image.shape[0])
    if top:
        image = image[top:]
    if image.shape[1] == size[0] and image.shape[0] == size[1]:
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def gap_factor(gaps, factors, gap: float) -> float:
    """Covariance factor of a pair ``gap`` frames apart: piecewise linear in the calibrated
    gaps, held constant beyond the first and the last (``gaps`` increasing)."""
    return float(np.interp(gap, np.asarray(gaps, dtype=np.float64), np.asarray(factors, dtype=np.float64)))
