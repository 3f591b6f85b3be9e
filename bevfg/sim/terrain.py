"""The ground the city stands on: flat, or rolling hills of a chosen steepest grade."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import WorldConfig


@dataclass(frozen=True)
class Terrain:
    """Rolling ground height ``h(x, y) = A (sin(k x + a) + sin(k y + b))`` (0 when flat).

    The amplitude is chosen so the steepest grade is ``slope``.
    """

    amplitude: float = 0.0  # metres
    k: float = 0.0  # rad/m
    phase: tuple[float, float] = (0.0, 0.0)

    @staticmethod
    def make(cfg: WorldConfig, rng: np.random.Generator) -> Terrain:
        phase = (float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi)))
        if cfg.slope <= 0:
            return Terrain(0.0, 0.0, phase)
        k = 2 * np.pi / cfg.slope_wavelength_m
        return Terrain(cfg.slope / (k * np.sqrt(2.0)), k, phase)

    @property
    def flat(self) -> bool:
        return self.amplitude == 0.0

    def height(self, x, y) -> np.ndarray:
        """Ground height (metres) at world (x, y); broadcasts."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self.flat:
            return np.zeros(np.broadcast(x, y).shape)
        return self.amplitude * (np.sin(self.k * x + self.phase[0]) + np.sin(self.k * y + self.phase[1]))

    def gradient(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dx, dh/dy) at world (x, y)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self.flat:
            z = np.zeros(np.broadcast(x, y).shape)
            return z, z
        a, k = self.amplitude, self.k
        return a * k * np.cos(k * x + self.phase[0]), a * k * np.cos(k * y + self.phase[1])
