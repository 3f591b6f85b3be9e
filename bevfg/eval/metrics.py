"""The paper's metrics on associated trajectories (pure numpy, vectorised).

Every function takes ground truth and estimate already associated pose by pose
(:func:`bevfg.eval.associate`): ``Trajectory`` objects or (N, 3, 3) SE(2) / (N, 4, 4)
SE(3) arrays of body poses ``T_wk``; SE(2) is lifted to the z = 0 plane.

- :func:`rte_rre`: KITTI odometry devkit relative errors (``evaluate_odometry.cpp``).
- :func:`ate`: absolute trajectory error after Umeyama alignment (as evo's APE,
  translation part).
- :func:`scale_drift`: the paper's ``D_scale = 1/N sum_i |log2(d_i / d_i^GT)|``.
- :func:`scale_by_first_m`: the paper's "scaled by the first 10 m of ground truth".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from bevfg.eval._checks import EvalError, as_pair
from bevfg.eval.alignment import Align, Similarity, umeyama
from bevfg.geometry import se3_to_se2
from bevfg.types import Trajectory

#: The KITTI odometry benchmark's segment lengths, metres.
KITTI_LENGTHS: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)

_DEG_PER_100M = 180.0 / np.pi * 100.0  # rad/m -> deg/100 m


def _path_dist(positions: np.ndarray) -> np.ndarray:
    """Cumulative path length (N,) of positions (N, d), as the devkit's trajectoryDistances."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(steps)])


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
    L = np.asarray(list(lengths), dtype=np.float64).reshape(-1)
    if len(L) == 0 or not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise EvalError(f"segment lengths must be positive and finite, got {list(lengths)}")
    if int(step) < 1:
        raise EvalError(f"segment step must be >= 1 frame, got {step}")
    step = int(step)
    if planar:
        G, E = se3_to_se2(P_gt), se3_to_se2(P_est)
        dist = _path_dist(G[:, :2, 2])
    else:
        G, E = P_gt, P_est
        dist = _path_dist(G[:, :3, 3])
    n = len(G)
    starts = np.arange(0, n, step)
    # Last frame of every (start, length): first index with dist > dist[start] + L. dist is
    # non-decreasing, so searchsorted(side="right") finds it; == n means the path is too short.
    last = np.searchsorted(dist, dist[starts][:, None] + L[None, :], side="right")  # (S0, nL)
    valid = last < n
    f_idx = np.broadcast_to(starts[:, None], last.shape)[valid]
    l_idx = last[valid]
    seg_len = np.broadcast_to(L[None, :], last.shape)[valid]
    used = L[valid.any(axis=0)]
    skipped = L[~valid.any(axis=0)]
    if len(f_idx) == 0:
        raise EvalError(
            f"no segment fits: the ground-truth path is {dist[-1]:.2f} m long, the shortest requested "
            f"segment {L.min():g} m; pass shorter lengths"
        )
    # A general inverse, as the devkit's Matrix::inv: rotations read from 7-digit KITTI files are
    # orthonormal only to ~2e-7, and R^T as the inverse would leave that residue in the error.
    inv = np.linalg.inv
    d = G.shape[-1] - 1
    rel_gt = inv(G[f_idx]) @ G[l_idx]
    rel_est = inv(E[f_idx]) @ E[l_idx]
    err = inv(rel_est) @ rel_gt  # devkit: pose_error = inv(delta_result) * delta_gt
    t_err = np.linalg.norm(err[:, :d, d], axis=-1)
    if planar:
        r_err = np.abs(np.arctan2(err[:, 1, 0], err[:, 0, 0]))
    else:
        # The devkit's arccos((tr(R) - 1) / 2), written as atan2(|vee(R - R^T)| / 2, (tr(R) - 1) / 2):
        # the same angle, without arccos's loss of precision near 0 (1e-8 rad for an exact estimate).
        R = err[:, :3, :3]
        cos = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
        vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
        r_err = np.arctan2(0.5 * np.linalg.norm(vee, axis=-1), cos)
    per = []
    for length in used:
        m = seg_len == length
        per.append(
            LengthError(
                float(length),
                int(m.sum()),
                float(np.mean(t_err[m] / length) * 100.0),
                float(np.mean(r_err[m] / length) * _DEG_PER_100M),
            )
        )
    return RteRreResult(
        rte_pct=float(np.mean(t_err / seg_len) * 100.0),
        rre_deg_per_100m=float(np.mean(r_err / seg_len) * _DEG_PER_100M),
        per_length=tuple(per),
        lengths_used=tuple(float(v) for v in used),
        lengths_skipped=tuple(float(v) for v in skipped),
        n_segments=len(f_idx),
        step=step,
        planar=planar,
        t_err=t_err,
        r_err=r_err,
        seg_length=seg_len.copy(),
        first=f_idx.copy(),
        last=l_idx.copy(),
    )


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


# --------------------------------------------------------------------------- scale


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
    dist = _path_dist(p_gt)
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
    dist_gt = _path_dist(P_gt[:, :3, 3])
    k = int(np.searchsorted(dist_gt, first_m, side="left"))
    if k >= len(dist_gt):
        raise EvalError(f"cannot scale by the first {first_m:g} m: the ground-truth path is only {dist_gt[-1]:.2f} m")
    len_est = float(_path_dist(P_est[: k + 1, :3, 3])[-1])
    if len_est <= 1e-12 * max(1.0, first_m):
        raise EvalError(f"cannot scale by the first {first_m:g} m: the estimate does not move in frames 0..{k}")
    traj = est if isinstance(est, Trajectory) else Trajectory(np.arange(len(P_est), dtype=np.float64), est)
    scale = float(dist_gt[k]) / len_est
    return ScaleFirstResult(scale, float(first_m), k, float(dist_gt[k]), len_est, scale_trajectory(traj, scale))
