"""Umeyama alignment of point sets: SE(d) and Sim(d), d = 2 (ground plane) or 3.

Umeyama, "Least-squares estimation of transformation parameters between two point
patterns", IEEE TPAMI 13(4), 1991. Given src points x_k and dst points y_k, find
``s, R, t`` minimising ``sum_k |y_k - (s R x_k + t)|^2``:

- Eq. (34)-(35): means mu_x, mu_y and the variance sigma_x^2 = mean |x_k - mu_x|^2;
- Eq. (38): the cross-covariance Sigma_xy = mean (y_k - mu_y)(x_k - mu_x)^T = U D V^T;
- Eq. (39)-(40): S = I, or diag(1, ..., 1, -1) when det(U) det(V) < 0;  R = U S V^T;
- Eq. (42): s = tr(D S) / sigma_x^2 (s = 1 for a rigid alignment);
- Eq. (41): t = mu_y - s R mu_x.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from bevfg.eval._checks import EvalError


class Align(str, Enum):
    """Alignment of the estimate to the ground truth before the absolute error."""

    NONE = "none"  #: no alignment
    SE3 = "se3"  #: rotation + translation in 3-D
    SIM3 = "sim3"  #: rotation + translation + scale in 3-D
    SE2 = "se2"  #: rotation about z + translation in the ground plane (x, y)
    SIM2 = "sim2"  #: SE2 plus scale

    @classmethod
    def parse(cls, value: Align | str) -> Align:
        try:
            return cls(value.value if isinstance(value, Align) else str(value).lower())
        except ValueError:
            raise EvalError(f"unknown alignment {value!r}; choose from {[m.value for m in cls]}") from None

    @property
    def dim(self) -> int:
        """2 for the planar alignments, else 3."""
        return 2 if self in (Align.SE2, Align.SIM2) else 3

    @property
    def with_scale(self) -> bool:
        return self in (Align.SIM3, Align.SIM2)


@dataclass(frozen=True)
class Similarity:
    """``y = s R x + t`` in d dimensions.

    Attributes:
        R: (d, d) rotation, det +1.
        t: (d,) translation, metres.
        s: scale (1 for a rigid alignment).
        rank: rank of the cross-covariance; below d - 1 the points were degenerate
            (all equal) and the rotation is arbitrary.
    """

    R: np.ndarray
    t: np.ndarray
    s: float = 1.0
    rank: int = 0

    @classmethod
    def identity(cls, d: int = 3) -> Similarity:
        return cls(np.eye(d), np.zeros(d), 1.0, d)

    def apply(self, pts: np.ndarray) -> np.ndarray:
        """Transform points (N, d) -> (N, d)."""
        return self.s * np.asarray(pts, dtype=np.float64) @ self.R.T + self.t

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """Transform (N, 4, 4) SE(3) poses: rotation R (lifted about z when d = 2) and
        positions ``s R p + t``. The result is a pose array (rotations stay orthonormal)."""
        poses = np.asarray(poses, dtype=np.float64).copy()
        d = len(self.t)
        R3 = np.eye(3)
        R3[:d, :d] = self.R
        t3 = np.zeros(3)
        t3[:d] = self.t
        poses[:, :3, :3] = R3 @ poses[:, :3, :3]
        poses[:, :3, 3] = self.s * poses[:, :3, 3] @ R3.T + t3
        return poses

    def to_dict(self) -> dict:
        return {"R": self.R.tolist(), "t": self.t.tolist(), "s": float(self.s), "rank": int(self.rank)}


def umeyama(src: np.ndarray, dst: np.ndarray, *, with_scale: bool = False) -> Similarity:
    """The similarity (or rigid) transform taking ``src`` onto ``dst`` in least squares.

    Args:
        src: (N, d) points to move (the estimate), d = 2 or 3.
        dst: (N, d) target points (the ground truth).
        with_scale: estimate the scale s (Sim(d)); else s = 1 (SE(d)).
    Returns:
        Similarity with ``dst ≈ s R src + t``. Collinear points (rank d - 1 in 3-D) still
        give the least-squares optimum (the rotation about the line is then arbitrary);
        identical points give s = 1 and R = I with rank 0.
    Raises:
        EvalError: shapes differ, d not in (2, 3), or N < 1.
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] not in (2, 3) or len(x) < 1:
        raise EvalError(f"umeyama needs two (N, 2) or (N, 3) point sets of equal shape, got {x.shape} and {y.shape}")
    n, d = x.shape
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)  # Eq. (34), (35)
    xc, yc = x - mu_x, y - mu_y
    var_x = float(np.sum(xc * xc)) / n  # Eq. (36)
    cov = yc.T @ xc / n  # Eq. (38), (d, d)
    U, D, Vt = np.linalg.svd(cov)
    rank = int(np.sum(D > np.finfo(np.float64).eps * max(1.0, D[0])))
    S = np.ones(d)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:  # Eq. (39)
        S[-1] = -1.0
    R = (U * S) @ Vt  # Eq. (40)
    if with_scale and var_x > 0.0:
        s = float(np.sum(D * S)) / var_x  # Eq. (42)
    else:
        s = 1.0
    t = mu_y - s * R @ mu_x  # Eq. (41)
    return Similarity(R, t, s, rank)
