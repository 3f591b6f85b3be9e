"""The paper's scale metrics on associated trajectories (pure numpy).

- :func:`scale_drift`: ``D_scale = 1/N sum_i |log2(d_i / d_i^GT)|`` over consecutive
  ground-truth path segments (:func:`scale_segments`).
- :func:`scale_by_first_m`: the paper's "scaled by the first 10 m of ground truth"
  (:func:`scale_trajectory` applies a scale).

Inputs as for :mod:`bevfg.eval.metrics`: ``Trajectory`` objects or (N, 3, 3) SE(2) /
(N, 4, 4) SE(3) arrays of body poses, associated pose by pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bevfg.eval._checks import EvalError, as_pair, path_dist
from bevfg.types import Trajectory

__all__ = [
    "ScaleDriftResult",
    "ScaleFirstResult",
    "scale_by_first_m",
    "scale_drift",
    "scale_segments",
    "scale_trajectory",
]


@dataclass(frozen=True)
class ScaleDriftResult:
    """The paper's scale-drift metric over consecutive ground-truth path segments.

    Attributes:
        d_scale: ``mean_i |log2(d_i / d_i^GT)|``; +inf when some estimated segment has
            zero displacement (the estimate did not move).
        segment_m: target ground-truth path length of a segment, metres.
        n_segments: segments used.
        n_skipped: segments dropped because their ground-truth displacement was under
            ``min_disp_frac`` of their path length (turning on the spot, U-turns).
        first, last: (M,) frame indices bounding each segment.
        dist_mid_m: (M,) ground-truth path length at each segment's middle, metres.
        d_est, d_gt: (M,) straight-line displacements |p_last - p_first|, metres.
        log2_ratio: (M,) ``log2(d_est / d_gt)``: the local scale factor, in octaves.
    """

    d_scale: float
    segment_m: float
    n_segments: int
    n_skipped: int
    first: np.ndarray = field(repr=False, compare=False)
    last: np.ndarray = field(repr=False, compare=False)
    dist_mid_m: np.ndarray = field(repr=False, compare=False)
    d_est: np.ndarray = field(repr=False, compare=False)
    d_gt: np.ndarray = field(repr=False, compare=False)
    log2_ratio: np.ndarray = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        return {
            "d_scale": self.d_scale if np.isfinite(self.d_scale) else None,
            "d_scale_finite": bool(np.isfinite(self.d_scale)),
            "segment_m": self.segment_m,
            "n_segments": self.n_segments,
            "n_skipped": self.n_skipped,
        }


def scale_segments(dist: np.ndarray, segment_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive segments of ``segment_m`` metres of path: (first, last) frame indices.

    Boundary m is the first frame with ``dist >= m * segment_m`` (m = 0, 1, ...); a
    trailing partial segment is dropped; a single step longer than ``segment_m`` makes one
    longer segment rather than empty ones.
    """
    n_seg = int(np.floor(dist[-1] / segment_m + 1e-12))
    bounds = np.searchsorted(dist, np.arange(n_seg + 1) * segment_m, side="left")
    bounds = np.unique(bounds[bounds < len(dist)])
    return bounds[:-1], bounds[1:]


def scale_drift(
    gt: Trajectory | np.ndarray,
    est: Trajectory | np.ndarray,
    *,
    segment_m: float = 10.0,
    min_disp_frac: float = 0.5,
    planar: bool = False,
) -> ScaleDriftResult:
    """``D_scale = 1/N sum_i |log2(d_i / d_i^GT)|`` (paper, Sec. Scale Consistency Analysis).

    Segment i runs between consecutive frames where the ground-truth path length crosses
    multiples of ``segment_m`` (see :func:`scale_segments`); ``d_i`` and ``d_i^GT`` are the
    straight-line displacements of estimate and ground truth between its first and last
    frame (3-D, or (x, y) when ``planar``). Displacements, unlike poses, need no alignment
    and are invariant to any rigid transform of the estimate; an estimate scaled by s
    gives exactly ``|log2 s|``.

    Args:
        gt, est: associated trajectories.
        segment_m: ground-truth path length of a segment, metres.
        min_disp_frac: drop segments whose ground-truth displacement is below this fraction
            of their ground-truth path length (ill-conditioned ratios).
        planar: use (x, y) only.
    Raises:
        EvalError: bad input, or no segment of ``segment_m`` fits the path.
    """
    P_gt, P_est = as_pair(gt, est)
    if not (segment_m > 0 and np.isfinite(segment_m)):
        raise EvalError(f"scale-drift segment length must be positive, got {segment_m}")
    d = 2 if planar else 3
    p_gt, p_est = P_gt[:, :d, 3], P_est[:, :d, 3]
    dist = path_dist(p_gt)
    first, last = scale_segments(dist, segment_m)
    if len(first) == 0:
        raise EvalError(
            f"no scale-drift segment fits: the ground-truth path is {dist[-1]:.2f} m long, "
            f"the segment {segment_m:g} m; pass a shorter segment_m"
        )
    d_gt = np.linalg.norm(p_gt[last] - p_gt[first], axis=-1)
    d_est = np.linalg.norm(p_est[last] - p_est[first], axis=-1)
    keep = d_gt >= min_disp_frac * (dist[last] - dist[first])
    if not keep.any():
        raise EvalError(f"every {segment_m:g} m segment turns back on itself (displacement < {min_disp_frac} x path)")
    first, last, d_gt, d_est = first[keep], last[keep], d_gt[keep], d_est[keep]
    with np.errstate(divide="ignore"):
        ratio = np.log2(d_est / d_gt)  # -inf where the estimate did not move
    return ScaleDriftResult(
        d_scale=float(np.mean(np.abs(ratio))),
        segment_m=float(segment_m),
        n_segments=len(first),
        n_skipped=int((~keep).sum()),
        first=first,
        last=last,
        dist_mid_m=0.5 * (dist[first] + dist[last]),
        d_est=d_est,
        d_gt=d_gt,
        log2_ratio=ratio,
    )


@dataclass(frozen=True)
class ScaleFirstResult:
    """Scale of an estimate fixed by the first metres of ground truth.

    Attributes:
        scale: factor applied to the estimate's translations (about its first position).
        first_m: requested ground-truth distance, metres.
        frame: first frame where the ground-truth path reaches ``first_m``.
        gt_length_m, est_length_m: path lengths of ground truth and estimate up to ``frame``.
        est: the scaled estimate.
    """

    scale: float
    first_m: float
    frame: int
    gt_length_m: float
    est_length_m: float
    est: Trajectory = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("scale", "first_m", "frame", "gt_length_m", "est_length_m")}


def scale_trajectory(traj: Trajectory, scale: float) -> Trajectory:
    """Scale a trajectory's translations about its first position (rotations unchanged)."""
    P = np.array(traj.poses, dtype=np.float64)
    d = P.shape[-1] - 1
    p0 = P[0, :d, d].copy()
    P[:, :d, d] = p0 + scale * (P[:, :d, d] - p0)
    return Trajectory(traj.stamps, P, traj.frame_ids)


def scale_by_first_m(
    gt: Trajectory | np.ndarray, est: Trajectory | np.ndarray, *, first_m: float = 10.0
) -> ScaleFirstResult:
    """Scale the estimate so its path length over the first ``first_m`` metres of ground truth
    matches the ground truth's (the paper's preprocessing for methods without metric scale).

    ``k`` = first frame with ground-truth path length >= ``first_m``;
    ``scale = len_gt(0..k) / len_est(0..k)`` (path lengths, robust to a curved start).

    Raises:
        EvalError: the ground truth is shorter than ``first_m`` or the estimate does not move.
    """
    P_gt, P_est = as_pair(gt, est)
    if not (first_m > 0 and np.isfinite(first_m)):
        raise EvalError(f"first_m must be positive, got {first_m}")
    dist_gt = path_dist(P_gt[:, :3, 3])
    k = int(np.searchsorted(dist_gt, first_m, side="left"))
    if k >= len(dist_gt):
        raise EvalError(f"cannot scale by the first {first_m:g} m: the ground-truth path is only {dist_gt[-1]:.2f} m")
    len_est = float(path_dist(P_est[: k + 1, :3, 3])[-1])
    if len_est <= 1e-12 * max(1.0, first_m):
        raise EvalError(f"cannot scale by the first {first_m:g} m: the estimate does not move in frames 0..{k}")
    traj = est if isinstance(est, Trajectory) else Trajectory(np.arange(len(P_est), dtype=np.float64), est)
    scale = float(dist_gt[k]) / len_est
    return ScaleFirstResult(scale, float(first_m), k, float(dist_gt[k]), len_est, scale_trajectory(traj, scale))
