"""The simulated camera: intrinsics and mount of a config (or a camera preset), and its pose when
the shutter opens (motion blur)."""

from __future__ import annotations

import numpy as np

from bevfg.geometry import R_BODY_CAM
from bevfg.sim.config import CAMERA_PRESETS, Facing, SimConfig
from bevfg.sim.effects import interpolate_pose
from bevfg.types import Camera


def make_camera(cfg: SimConfig, rng: np.random.Generator | None = None) -> Camera:
    """Pinhole camera of the config: square pixels, principal point at the image centre; with a
    ``camera.preset``, the preset's native K scaled to the image size (:meth:`Camera.resized`).

    ``T_body_cam = [Rz(pi if rear) @ Ry(pitch) @ R_BODY_CAM, (0, 0, height)]``: a positive
    pitch about the body y (left) axis tips the optical axis down. ``camera.random``: pitch,
    height and (without a preset) hfov drawn from ``rng`` (required then).
    """
    c = cfg.camera
    pitch, height, hfov = c.pitch_deg, c.height_m, c.hfov_deg
    if c.random:
        if rng is None:
            raise ValueError("make_camera: camera.random needs a random generator")
        pitch, height, hfov = (float(rng.uniform(*r)) for r in (c.pitch_range_deg, c.height_range_m, c.hfov_range_deg))
    if c.preset != "none":
        pr = CAMERA_PRESETS[c.preset]
        K0 = np.array([[pr.fx, 0.0, pr.cx], [0.0, pr.fy, pr.cy], [0.0, 0.0, 1.0]])
        K = Camera(K0, np.eye(4), pr.width, pr.height).resized(c.width, c.height).K
    else:
        fx = (c.width / 2) / np.tan(np.radians(hfov) / 2)
        K = np.array([[fx, 0.0, (c.width - 1) / 2], [0.0, fx, (c.height - 1) / 2], [0.0, 0.0, 1.0]])
    p = np.radians(pitch)
    Ry = np.array([[np.cos(p), 0.0, np.sin(p)], [0.0, 1.0, 0.0], [-np.sin(p), 0.0, np.cos(p)]])
    R = Ry @ R_BODY_CAM
    if c.facing is Facing.REAR:
        R = np.diag([-1.0, -1.0, 1.0]) @ R
    T = np.eye(4)
    T[:3, :3] = R
    T[2, 3] = height
    return Camera(K, T, c.width, c.height)


def shutter_pose(sim, f: int, shutter_s: float, rate_hz: float) -> np.ndarray:
    """Camera pose (4, 4) ``shutter_s`` seconds before frame f of a SimResult, interpolated in its ``rate_hz`` log
    (extrapolated before its first sample)."""
    tq = sim.frame_log_idx[f] - shutter_s * rate_hz
    k0 = int(np.clip(np.floor(tq), 0, len(sim.T_Wb) - 2))
    T_bc = sim.camera.T_body_cam
    return interpolate_pose(sim.T_Wb[k0] @ T_bc, sim.T_Wb[k0 + 1] @ T_bc, float(tq - k0))
