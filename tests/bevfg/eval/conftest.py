"""Synthetic trajectories with hand-computable metrics."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import se2, se2_to_se3
from bevfg.types import Trajectory


def chain_se2(steps: np.ndarray) -> np.ndarray:
    """Compose SE(2) steps (N-1, 3, 3) into poses (N, 3, 3) starting at the identity."""
    P = [np.eye(3)]
    for s in steps:
        P.append(P[-1] @ s)
    return np.array(P)


def straight_line(n: int = 1001, step_m: float = 1.0) -> Trajectory:
    """Body poses along x, ``step_m`` apart: path length (n - 1) * step_m exactly."""
    x = np.arange(n) * step_m
    return Trajectory(np.arange(n) * 0.1, se2(x, 0.0, 0.0))


def curvy_path(n: int = 1200, seed: int = 0, se3: bool = True) -> Trajectory:
    """A smooth winding 3-D (or SE(2)) body path, ~1 m per step, with gentle hills."""
    rng = np.random.default_rng(seed)
    yaw_rate = np.convolve(rng.normal(0, 0.03, n + 50), np.ones(50) / 50, mode="valid")[: n - 1]
    P2 = chain_se2(se2(1.0, 0.0, yaw_rate))
    if not se3:
        return Trajectory(np.arange(n) * 0.1, P2)
    P = se2_to_se3(P2)
    P[:, 2, 3] = 3.0 * np.sin(np.arange(n) / 150.0)
    return Trajectory(np.arange(n) * 0.1, P)


@pytest.fixture
def line() -> Trajectory:
    return straight_line()


@pytest.fixture
def curvy() -> Trajectory:
    return curvy_path()
