"""Plain-data types shared by every part of bevfg (numpy only, no torch, no GTSAM).

Conventions are those of :mod:`bevfg.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Timestamped poses of one frame (body or camera) in a world frame.

    Attributes:
        stamps: (N,) seconds, strictly increasing unless ``check`` is off.
        poses: (N, 3, 3) SE(2) or (N, 4, 4) SE(3) matrices ``T_wk``.
        frame_ids: (N,) integer frame indices of the sequence the poses belong to.
    """

    stamps: np.ndarray
    poses: np.ndarray
    frame_ids: np.ndarray | None = None

    def __post_init__(self):
        stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] not in ((3, 3), (4, 4)):
            raise ValueError(f"poses must be (N, 3, 3) or (N, 4, 4), got {poses.shape}")
        if len(stamps) != len(poses):
            raise ValueError(f"{len(stamps)} stamps for {len(poses)} poses")
        ids = self.frame_ids
        ids = np.arange(len(poses)) if ids is None else np.asarray(ids, dtype=np.int64)
        if len(ids) != len(poses):
            raise ValueError(f"{len(ids)} frame ids for {len(poses)} poses")
        object.__setattr__(self, "stamps", stamps)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "frame_ids", ids)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def is_se2(self) -> bool:
        return self.poses.shape[-1] == 3

    def select(self, index) -> Trajectory:
        """Sub-trajectory at an index array, slice or boolean mask."""
        return Trajectory(self.stamps[index], self.poses[index], self.frame_ids[index])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera rigidly mounted on the vehicle.

    Attributes:
        K: (3, 3) intrinsics for images of ``width`` x ``height`` pixels.
        T_body_cam: (4, 4) camera-to-body transform.
    """

    K: np.ndarray
    T_body_cam: np.ndarray
    width: int
    height: int

    def resized(self, width: int, height: int) -> Camera:
        """The same camera for images resized (not cropped) to ``width`` x ``height``."""
        K = np.array(self.K, dtype=np.float64)
        sx, sy = width / self.width, height / self.height
        K[0, :] *= sx
        K[1, :] *= sy
        # Pixel centres stay at integer + 0.5 under a resize: cx' + 0.5 = (cx + 0.5) * s.
        K[0, 2] = (self.K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * sy - 0.5
        return Camera(K, np.array(self.T_body_cam, dtype=np.float64), int(width), int(height))


class MatchFailure(Enum):
    """Why a front end's ``match`` gave no usable relative pose (``RelativePose.failure``)."""

    TOO_FEW_MATCHES = "too_few_matches"  # fewer correspondences than the solver needs
    TOO_FEW_INLIERS = "too_few_inliers"  # the robust fit kept too few of them
    DEGENERATE = "degenerate"  # the solve is ill-conditioned (collinear points, no weight, ...)
    LOW_PARALLAX = "low_parallax"  # the image moved too little for a monocular pair
    ESSENTIAL_FAILED = "essential_failed"  # no essential matrix was found


@dataclass(frozen=True)
class RelativePose:
    """One relative-pose measurement between frames i and j (i before j).

    Attributes:
        i, j: frame indices.
        T_ij: (3, 3) SE(2) pose of j seen from i (``inv(T_wi) @ T_wj``).
        cov: (3, 3) covariance in the local tangent order (x, y, theta), or None when
            the front end gives none.
        score: front-end confidence (larger is better), e.g. the sum of match weights.
        ok: False when the solver flagged the result as degenerate.
        diagnostics: free-form scalars for logging (``edges.csv``).
        failure: why the match failed, when the front end says (never set with ``ok`` true).
    """

    i: int
    j: int
    T_ij: np.ndarray
    cov: np.ndarray | None = None
    score: float = 1.0
    ok: bool = True
    diagnostics: dict[str, float] = field(default_factory=dict)
    failure: MatchFailure | None = None

    def __post_init__(self):
        if self.ok and self.failure is not None:
            raise ValueError(f"a relative pose with ok=True cannot carry failure {self.failure}")


@dataclass(frozen=True)
class WheelLog:
    """Wheel odometry (or any vehicle speed source) samples on the camera clock.

    Attributes:
        t: (M,) seconds, strictly increasing.
        v: (M,) forward speed of the body origin, m/s.
        omega: (M,) yaw rate from the wheel speed difference, rad/s (positive = left turn);
            None for a speed-only log (a CAN speed, an INS velocity): the yaw then comes
            from the gyro.
        v_left, v_right: (M,) wheel speeds in m/s when the source gives them.
        v_lat: (M,) lateral speed of the body origin, m/s (positive = left), when the
            source measures it (an INS); None = no lateral motion (non-holonomic).
    """

    t: np.ndarray
    v: np.ndarray
    omega: np.ndarray | None
    v_left: np.ndarray | None = None
    v_right: np.ndarray | None = None
    v_lat: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def speed_only(self) -> bool:
        """True when the log has no yaw rate (``omega`` is None)."""
        return self.omega is None


@dataclass(frozen=True)
class ImuLog:
    """Gyro samples on the camera clock.

    Attributes:
        t: (M,) seconds, strictly increasing.
        gyro_z: (M,) yaw rate about body z (up), rad/s.
        gyro_x, gyro_y: (M,) rates about body x (forward) and y (left), rad/s, when the
            source logs all three axes (the levelled network's pitch and roll come from them).
    """

    t: np.ndarray
    gyro_z: np.ndarray
    gyro_x: np.ndarray | None = None
    gyro_y: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def three_axis(self) -> bool:
        """Whether the log has all three axes."""
        return self.gyro_x is not None and self.gyro_y is not None

    def rates(self) -> np.ndarray:
        """Body rates (M, 3): x, y, z (a three-axis log only)."""
        if not self.three_axis:
            raise ValueError("the IMU log has the z axis only (no gyro_x, gyro_y)")
        return np.stack([self.gyro_x, self.gyro_y, self.gyro_z], axis=1)
