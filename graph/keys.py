"""The smoother's variables and their GTSAM keys (``gtsam.symbol_shorthand``), in one place.

- ``pose_key(k)`` = X(k): the Pose2 ``T_wk`` of frame k;
- ``bias_key(k)`` = B(k): the gyro yaw-rate bias at frame k, rad/s (``bias_model: state``);
- ``SCALE_KEY`` = S(0): the one wheel scale error s of the sequence, wheel distance =
  (1 + s) x true distance (``scale_model: state``).
"""

from __future__ import annotations

from gtsam.symbol_shorthand import B, S, X

__all__ = ["SCALE_KEY", "bias_key", "pose_key"]

#: The wheel scale state S(0).
SCALE_KEY: int = S(0)


def pose_key(k: int) -> int:
    """Key X(k) of frame k's pose."""
    return X(k)


def bias_key(k: int) -> int:
    """Key B(k) of the gyro bias state at frame k."""
    return B(k)
