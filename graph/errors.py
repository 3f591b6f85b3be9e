"""Errors of the graph back end (all :class:`bevfg.errors.BevfgError`, so the CLI prints them plainly)."""

from __future__ import annotations

from bevfg.errors import BevfgError

__all__ = ["GraphInputError", "SensorCoverageError"]


class SensorCoverageError(BevfgError, ValueError):
    """A wheel or gyro log does not cover the requested interval (or has a gap inside it)."""

    def __init__(self, what: str, t0: float, t1: float, message: str):
        self.what, self.t0, self.t1 = what, float(t0), float(t1)
        super().__init__(f"{what} log: interval [{t0:.6f}, {t1:.6f}] s: {message}")


class GraphInputError(BevfgError, ValueError):
    """A call to the smoother that cannot be honoured (e.g. frame indices not increasing)."""
