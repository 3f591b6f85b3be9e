"""The paper's metrics on associated trajectories (pure numpy, vectorised).

Every function takes ground truth and estimate already associated pose by pose
(:func:`bevfg.eval.associate`): ``Trajectory`` objects or (N, 3, 3) SE(2) / (N, 4, 4)
SE(3) arrays of body poses ``T_wk``; SE(2) is lifted to the z = 0 plane.

- :func:`rte_rre`: KITTI odometry devkit relative errors (``evaluate_odometry.cpp``).
- :func:`ate`: absolute trajectory error after Umeyama alignment (as evo's APE,
  translation part).
- :func:`log2_ratio`: the paper's composite ``log2(ATE_SE3 / ATE_Sim3)``.

The scale metrics (D_scale, scaling by the first metres) are in :mod:`bevfg.eval.scale`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from bevfg.eval._checks import EvalError, as_pair, path_dist
from bevfg.eval.alignment import Align, Similarity, umeyama
from bevfg.geometry import se3_to_se2
from bevfg.types import Trajectory

#: The KITTI odometry benchmark's segment lengths, metres.
KITTI_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)

_DEG_PER_100M = 180.0 / np.pi * 100.0  # rad/m -> deg/100 m


# --------------------------------------------------------------------------- RTE / RRE


@dataclass(frozen=True)
class LengthError:
    """Relative errors of the segments of one length.

    Attributes:
        length_m: segment length, metres of ground-truth path.
        n_segments: number of segments of this length.
        rte_pct: mean of t_err / length, percent.
        rre_deg_per_100m: mean of r_err / length, degrees per 100 m.
    """

    length_m: float
    n_segments: int
    rte_pct: float
    rre_deg_per_100m: float


@dataclass(frozen=True)
class RteRreResult:
    """KITTI-protocol relative errors, pooled over all segments of all used lengths.

    Attributes:
        rte_pct: mean over segments of |t_err| / length, percent (devkit's t_err x 100).
        rre_deg_per_100m: mean over segments of r_err / length, deg per 100 m
            (devkit's rad/m x 180/pi x 100).
        per_length: breakdown for each used length.
        lengths_used: lengths with at least one segment, metres.
        lengths_skipped: requested lengths longer than any segment the path allows.
        n_segments: segments pooled.
        step: segment start spacing, frames.
        planar: True when computed in SE(2) (ground plane), False in SE(3).
        t_err, r_err, seg_length, first, last: (S,) per-segment values (metres, radians,
            metres, frame indices).
    """

    rte_pct: float
    rre_deg_per_100m: float
    per_length: tuple[LengthError, ...]
    lengths_used: tuple[float, ...]
    lengths_skipped: tuple[float, ...]
    n_segments: int
    step: int
    planar: bool
    t_err: np.ndarray = field(repr=False, compare=False)
    r_err: np.ndarray = field(repr=False, compare=False)
    seg_length: np.ndarray = field(repr=False, compare=False)
    first: np.ndarray = field(repr=False, compare=False)
    last: np.ndarray = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        return {
            "rte_pct": self.rte_pct,
            "rre_deg_per_100m": self.rre_deg_per_100m,
            "per_length": [vars(p).copy() for p in self.per_length],
            "lengths_used_m": list(self.lengths_used),
            "lengths_skipped_m": list(self.lengths_skipped),
            "n_segments": self.n_segments,
            "step_frames": self.step,
            "planar": self.planar,
        }


def rte_rre(
    gt: Trajectory | np.ndarray,
    est: Trajectory | np.ndarray,
    *,
    lengths: Sequence[float] = KITTI_LENGTHS,
    step: int = 10,
    planar: bool = False,
) -> RteRreResult:
    """Relative translation / rotation errors over segments, the KITTI devkit protocol.

    For every first frame ``f = 0, step, 2 step, ...`` and every length L, the last
    frame is the first ``l >= f`` with ``dist[l] > dist[f] + L`` (strictly greater, as
    the devkit), ``dist`` the cumulative ground-truth path length. With
    ``E = inv(inv(T_est_f) T_est_l) @ inv(T_gt_f) T_gt_l`` the segment's errors are
    ``t_err = |trans(E)|`` and ``r_err = arccos((tr(R_E) - 1) / 2)`` (SE(3): the rotation
    angle of E, computed with atan2 for precision near 0), or the planar ``|xy(E)|`` and
    ``|theta(E)|`` (SE(2), after projecting both trajectories to the ground plane, ``dist``
    then from the 2-D path). RTE = mean t_err / L (x 100 %),
    RRE = mean r_err / L (rad/m -> deg/100 m), pooled over all segments of all lengths.
    Invariant to any rigid (SE(3)) alignment of the estimate.

    Args:
        gt, est: associated trajectories (N poses each).
        lengths: segment lengths, metres; those no segment fits are reported as skipped.
        step: spacing of segment first frames, frames (devkit: 10).
        planar: SE(2) errors in the ground plane instead of SE(3).
    Raises:
        EvalError: mismatched/non-finite input, bad lengths, or no segment of any length fits.
    """
    P_gt, P_est = as_pair(gt, est)
    L, step = _segment_args(lengths, step)
    if planar:
        G, E = se3_to_se2(P_gt), se3_to_se2(P_est)
        dist = path_dist(G[:, :2, 2])
    else:
        G, E = P_gt, P_est
        dist = path_dist(G[:, :3, 3])
    f_idx, l_idx, seg_len, fits = kitti_segments(dist, L, step)
    t_err, r_err = _segment_errors(G, E, f_idx, l_idx, planar)
    used = L[fits]
    return RteRreResult(
        rte_pct=float(np.mean(t_err / seg_len) * 100.0),
        rre_deg_per_100m=float(np.mean(r_err / seg_len) * _DEG_PER_100M),
        per_length=_per_length(t_err, r_err, seg_len, used),
        lengths_used=tuple(float(v) for v in used),
        lengths_skipped=tuple(float(v) for v in L[~fits]),
        n_segments=len(f_idx),
        step=step,
        planar=planar,
        t_err=t_err,
        r_err=r_err,
        seg_length=seg_len.copy(),
        first=f_idx.copy(),
        last=l_idx.copy(),
    )


def _segment_args(lengths: Sequence[float], step: int) -> tuple[np.ndarray, int]:
    """Checked segment lengths (nL,) metres and start spacing, frames."""
    L = np.asarray(list(lengths), dtype=np.float64).reshape(-1)
    if len(L) == 0 or not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise EvalError(f"segment lengths must be positive and finite, got {list(lengths)}")
    if int(step) < 1:
        raise EvalError(f"segment step must be >= 1 frame, got {step}")
    return L, int(step)


def kitti_segments(
    dist: np.ndarray, lengths: np.ndarray, step: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The devkit's segments: from every ``step``-th frame f, for every length L, to the first
    frame l with ``dist[l] > dist[f] + L`` (strictly greater, as ``lastFrameFromSegmentLength``).

    Args:
        dist: (N,) cumulative ground-truth path length, metres (non-decreasing).
        lengths: (nL,) segment lengths, metres.
        step: spacing of first frames, frames.
    Returns:
        first, last: (S,) frame indices of the segments that fit, by first frame then length.
        seg_length: (S,) each segment's length, metres.
        fits: (nL,) bool, which lengths have at least one segment.
    Raises:
        EvalError: no segment of any length fits the path.
    """
    n = len(dist)
    starts = np.arange(0, n, step)
    # Last frame of every (start, length): first index with dist > dist[start] + L. dist is
    # non-decreasing, so searchsorted(side="right") finds it; == n means the path is too short.
    last = np.searchsorted(dist, dist[starts][:, None] + lengths[None, :], side="right")  # (S0, nL)
    valid = last < n
    f_idx = np.broadcast_to(starts[:, None], last.shape)[valid]
    if len(f_idx) == 0:
        raise EvalError(
            f"no segment fits: the ground-truth path is {dist[-1]:.2f} m long, the shortest requested "
            f"segment {lengths.min():g} m; pass shorter lengths"
        )
    return f_idx, last[valid], np.broadcast_to(lengths[None, :], last.shape)[valid], valid.any(axis=0)


def _segment_errors(
    G: np.ndarray, E: np.ndarray, first: np.ndarray, last: np.ndarray, planar: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(t_err (S,) metres, r_err (S,) radians) of each segment's relative-pose error
    ``inv(inv(E_f) E_l) @ inv(G_f) G_l`` (devkit: ``pose_error = inv(delta_result) * delta_gt``).

    Args:
        G, E: (N, d+1, d+1) ground-truth and estimated poses, SE(3) or (``planar``) SE(2).
        first, last: (S,) frame indices of the segments.
    """
    # A general inverse, as the devkit's Matrix::inv: rotations read from 7-digit KITTI files are
    # orthonormal only to ~2e-7, and R^T as the inverse would leave that residue in the error.
    # inv(inv(E_f) E_l) = inv(E_l) E_f: one inverse per pose, not three per segment.
    G_inv, E_inv = np.linalg.inv(G), np.linalg.inv(E)
    d = G.shape[-1] - 1
    rel_gt = G_inv[first] @ G[last]
    err = E_inv[last] @ E[first] @ rel_gt
    t_err = np.linalg.norm(err[:, :d, d], axis=-1)
    if planar:
        return t_err, np.abs(np.arctan2(err[:, 1, 0], err[:, 0, 0]))
    return t_err, _rotation_angle(err[:, :3, :3])


def _rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (S,) radians of rotations R (S, 3, 3): the devkit's ``arccos((tr(R) - 1) / 2)``,
    written as ``atan2(|vee(R - R^T)| / 2, (tr(R) - 1) / 2)``: the same angle, without
    arccos's loss of precision near 0 (1e-8 rad for an exact estimate)."""
    cos = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(vee, axis=-1), cos)


def _per_length(
    t_err: np.ndarray, r_err: np.ndarray, seg_length: np.ndarray, used: np.ndarray
) -> tuple[LengthError, ...]:
    """RTE/RRE of the segments of each used length (all arrays (S,) but ``used`` (nU,))."""
    per = []
    for length in used:
        m = seg_length == length
        per.append(
            LengthError(
                float(length),
                int(m.sum()),
                float(np.mean(t_err[m] / length) * 100.0),
                float(np.mean(r_err[m] / length) * _DEG_PER_100M),
            )
        )
    return tuple(per)


# --------------------------------------------------------------------------- ATE


@dataclass(frozen=True)
class AteResult:
    """Absolute trajectory error (translation) after alignment.

    Attributes:
        align: the alignment used.
        rmse, mean, median, max: of the per-pose position errors, metres.
        n: poses compared.
        alignment: the transform applied to the estimate (2-D for SE2/SIM2).
        errors: (N,) per-pose position errors, metres.
    """

    align: Align
    rmse: float
    mean: float
    median: float
    max: float
    n: int
    alignment: Similarity
    errors: np.ndarray = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        return {
            "align": self.align.value,
            "rmse_m": self.rmse,
            "mean_m": self.mean,
            "median_m": self.median,
            "max_m": self.max,
            "n": self.n,
            "alignment": self.alignment.to_dict(),
        }


def ate(gt: Trajectory | np.ndarray, est: Trajectory | np.ndarray, *, align: Align | str = Align.SE3) -> AteResult:
    """ATE: ``e_k = |p_gt_k - (s R p_est_k + t)|`` with (s, R, t) from :func:`umeyama`.

    SE3/SIM3 use the 3-D positions; SE2/SIM2 the (x, y) positions of body poses (z up),
    NONE compares the positions as given. RMSE = sqrt(mean e^2), as evo's APE
    (translation part) after ``align`` / ``align(correct_scale=True)``.

    Args:
        gt, est: associated trajectories (N poses each).
        align: an :class:`Align` or its string value.
    """
    mode = Align.parse(align)
    P_gt, P_est = as_pair(gt, est)
    d = mode.dim
    p_gt, p_est = P_gt[:, :d, 3], P_est[:, :d, 3]
    sim = Similarity.identity(d) if mode is Align.NONE else umeyama(p_est, p_gt, with_scale=mode.with_scale)
    e = np.linalg.norm(p_gt - sim.apply(p_est), axis=-1)
    return AteResult(
        align=mode,
        rmse=float(np.sqrt(np.mean(e * e))),
        mean=float(np.mean(e)),
        median=float(np.median(e)),
        max=float(np.max(e)),
        n=len(e),
        alignment=sim,
        errors=e,
    )


def log2_ratio(ate_rigid: float, ate_sim: float, eps: float = 1e-6) -> float:
    """The paper's composite ``log2(ATE_SE3 / ATE_Sim3)`` (> 0: scale drift inflates the error).

    ``eps`` (metres, default 1 µm) is added to both so that an exact estimate gives 0 and an
    exactly scaled one a large finite value instead of 0/0 or x/0; it changes real-world
    values (centimetres and more) by less than 1e-4.
    """
    return float(np.log2((ate_rigid + eps) / (ate_sim + eps)))


def path_and_heading(gt: np.ndarray, est: np.ndarray) -> tuple[float, float, float]:
    """Path-length ratio and accumulated heading change of two associated trajectories.

    Args:
        gt, est: (N, 4, 4) body poses (z up), the same frames in the same order.
    Returns:
        ``(path_ratio, heading_gt_deg, heading_est_deg)``: the estimate's path length over the
        ground truth's (positions in 3-D), and each trajectory's heading change from the
        first pose to the last, summed from the wrapped per-step yaw increments (so a turn of
        more than 180 degrees is counted in full); yaw of the body's x axis in the ground plane.
    """
    gt, est = np.asarray(gt, dtype=np.float64), np.asarray(est, dtype=np.float64)
    if gt.shape != est.shape or gt.ndim != 3 or gt.shape[1:] != (4, 4) or len(gt) < 2:
        raise EvalError(
            f"path_and_heading needs two (N >= 2, 4, 4) pose arrays of one shape, got {gt.shape} and {est.shape}"
        )
    gt_len = float(path_dist(gt[:, :3, 3])[-1])
    ratio = float(path_dist(est[:, :3, 3])[-1]) / gt_len if gt_len > 0 else float("nan")

    def turned(P):
        yaw = np.arctan2(P[:, 1, 0], P[:, 0, 0])
        return float(np.rad2deg(np.sum(np.angle(np.exp(1j * np.diff(yaw))))))

    return ratio, turned(gt), turned(est)
