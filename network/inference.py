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


def correlation_matrix(r) -> np.ndarray:
    """(3, 3) unit-diagonal matrix of the correlations ``r = (r_xy, r_xt, r_yt)`` of (x, y, theta)."""
    r_xy, r_xt, r_yt = (float(v) for v in r)
    return np.array([[1.0, r_xy, r_xt], [r_xy, 1.0, r_yt], [r_xt, r_yt, 1.0]])


def edge_shape_covariance(cov: np.ndarray, gap: float, shape: dict) -> np.ndarray:
    """An edge's covariance (3, 3) recalibrated in shape (``calibration.edge_shape`` of a model card).

    ``shape``: ``{"gaps": [g...], "scale": [[s_x, s_y, s_theta]...], "corr": [[r_xy, r_xt, r_yt]...]}``,
    one row per calibrated frame gap (increasing), interpolated piecewise linearly in ``gap`` and held
    beyond the first and the last. The result keeps ``cov``'s standard deviations times the gap's
    per-axis scales and replaces its correlations by the gap's: ``D C D`` with
    ``D = diag(s * sqrt(diag(cov)))`` and ``C`` the unit-diagonal matrix of ``r``. A convex combination
    of positive definite correlation matrices is one, so every interpolated ``C`` is.
    """
    gaps = np.asarray(shape["gaps"], dtype=np.float64)
    scale = np.asarray(shape["scale"], dtype=np.float64).reshape(len(gaps), 3)
    corr = np.asarray(shape["corr"], dtype=np.float64).reshape(len(gaps), 3)
    s = np.array([np.interp(gap, gaps, scale[:, a]) for a in range(3)])
    C = correlation_matrix([np.interp(gap, gaps, corr[:, a]) for a in range(3)])
    d = s * np.sqrt(np.diag(np.asarray(cov, dtype=np.float64)))
    return d[:, None] * C * d[None, :]


def check_edge_shape(shape) -> None:
    """Raise ValueError naming what is wrong with an edge shape (see :func:`edge_shape_covariance`)."""
    if not isinstance(shape, dict) or not {"gaps", "scale", "corr"} <= shape.keys():
        raise ValueError("needs gaps, scale and corr")
    try:
        gaps = np.asarray(shape["gaps"], dtype=np.float64)
        scale = np.asarray(shape["scale"], dtype=np.float64)
        corr = np.asarray(shape["corr"], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"not numbers ({e})") from None
    n = len(gaps)
    if gaps.ndim != 1 or n == 0 or np.any(np.diff(gaps) <= 0):
        raise ValueError(f"gaps must be increasing, got {shape['gaps']}")
    if scale.shape != (n, 3) or corr.shape != (n, 3):
        raise ValueError(f"scale and corr need {n} rows of 3, got shapes {scale.shape} and {corr.shape}")
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ValueError("scale must be finite and > 0")
    for r in corr:
        C = correlation_matrix(r)
        if not np.all(np.isfinite(C)) or np.linalg.eigvalsh(C).min() <= 0:
            raise ValueError(f"corr {list(r)} is no positive definite correlation matrix")
