"""The look of one sequence: time of day, sun and sky colours, haze and camera response."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import RenderConfig


@dataclass(frozen=True)
class Look:
    """The lighting and camera response of one sequence (drawn per seed)."""

    sun_dir: np.ndarray  # (3,) unit vector towards the sun, world frame
    sun_rgb: np.ndarray  # (3,) sun irradiance
    ambient_rgb: np.ndarray  # (3,) ambient (sky) irradiance
    zenith_rgb: np.ndarray  # (3,) sky colour overhead
    horizon_rgb: np.ndarray  # (3,) sky colour at the horizon
    haze_m: float  # haze distance, metres
    exposure: float
    contrast: float
    clouds: float  # cloud cover 0..1

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else float(v)) for k, v in self.__dict__.items()}


def make_look(cfg: RenderConfig, rng: np.random.Generator) -> Look:
    """Draw time of day, weather-like contrast and exposure."""
    u = rng.random()
    az = rng.uniform(0, 2 * np.pi)
    if u < cfg.dusk_prob:
        el = np.radians(rng.uniform(4.0, 12.0))
        sun = np.array([1.0, 0.62, 0.35]) * rng.uniform(1.4, 2.0)
        amb = np.array([0.35, 0.33, 0.42]) * rng.uniform(0.6, 0.9)
        zen, hor = np.array([0.25, 0.35, 0.6]), np.array([0.95, 0.65, 0.45])
        clouds = rng.uniform(0.0, 0.5)
    elif u < cfg.dusk_prob + cfg.overcast_prob:
        el = np.radians(rng.uniform(*cfg.sun_elevation_deg))
        sun = np.array([1.0, 1.0, 1.0]) * rng.uniform(0.25, 0.6)
        amb = np.array([0.8, 0.82, 0.86]) * rng.uniform(0.8, 1.1)
        zen, hor = np.array([0.62, 0.64, 0.68]), np.array([0.82, 0.83, 0.85])
        clouds = rng.uniform(0.7, 1.0)
    else:
        el = np.radians(rng.uniform(*cfg.sun_elevation_deg))
        sun = np.array([1.0, 0.96, 0.88]) * rng.uniform(1.6, 2.4)
        amb = np.array([0.42, 0.48, 0.6]) * rng.uniform(0.7, 1.0)
        zen, hor = np.array([0.22, 0.42, 0.8]), np.array([0.7, 0.8, 0.92])
        clouds = rng.uniform(0.0, 0.6)
    sun_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return Look(
        sun_dir,
        sun,
        amb,
        zen,
        hor,
        float(rng.uniform(*cfg.haze_m)),
        float(rng.uniform(*cfg.exposure)),
        float(rng.uniform(*cfg.contrast)),
        float(clouds),
    )
