"""``evaluate``: every metric of the paper for one estimate, as one typed result.

Steps: associate (index, frame or time) -> optional scale by the first metres of ground
truth -> a planar estimate against 3-D ground truth embedded on the ground plane of the
first frame -> RTE/RRE (KITTI devkit in SE(3), and SE(2) when planar) -> ATE after
SE(3)/Sim(3) (and SE(2)/Sim(2)) alignment -> log2(ATE_SE3 / ATE_Sim3) -> D_scale.

The primary RTE/RRE/ATE are the devkit's 3-D figures against the ground truth as given:
against 3-D ground truth they score a planar method as published tables do (its missing
pitch, roll and height count as error); the "planar" figures, SE(2) in the ground plane,
stay beside them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from bevfg.eval._checks import EvalError, as_poses, is_se2, path_dist
from bevfg.eval.alignment import Align
from bevfg.eval.association import Association
from bevfg.eval.association import associate as _associate
from bevfg.eval.metrics import KITTI_LENGTHS, AteResult, RteRreResult, ate, log2_ratio, path_and_heading, rte_rre
from bevfg.eval.scale import ScaleDriftResult, ScaleFirstResult, scale_by_first_m, scale_drift
from bevfg.geometry import se2_to_se3
from bevfg.types import Trajectory


def _nice_step(x: float) -> float:
    """Largest 1, 2 or 5 x 10^k not above x (x > 0)."""
    k = math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**k <= x:
            return m * 10.0**k
    return 10.0 ** (k - 1) * 5.0


#: Paths shorter than this (metres) get :func:`short_lengths` instead of 100..800 m: below
#: 200 m, 100 m segments start only in the first half of the path (one segment at 107 m).
SHORT_PATH_M = 200.0

#: ``EvalResult.protocol``: what the primary RTE/RRE/ATE were computed against.
PROTOCOL_3D = "devkit-3d"  # SE(3) against 3-D ground truth
PROTOCOL_PLANAR_GT = "devkit-planar-gt"  # SE(3) against ground truth that lies in the plane (= planar)


def short_lengths(path_m: float, n: int = 8) -> tuple[float, ...]:
    """Segment lengths for a path too short for 100..800 m: ``n`` multiples of a round step
    (1, 2, 5 x 10^k) with the longest below ``path_m``, e.g. 60 m -> 5, 10, ..., 40 m and
    95 m -> 10, 20, ..., 80 m."""
    if not path_m > 0:
        raise EvalError("the ground truth does not move (path length 0): no segment metrics")
    step = _nice_step(path_m / (n + 0.5))
    return tuple(step * k for k in range(1, n + 1))


def is_flat(P: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether SE(3) poses P (N, 4, 4) lie in the z = 0 plane with rotations about z only
    (SE(2) poses lifted by :func:`bevfg.geometry.se2_to_se3`)."""
    return bool(
        np.abs(P[:, 2, 3]).max() <= tol and np.abs(P[:, 2, :2]).max() <= tol and np.abs(P[:, :2, 2]).max() <= tol
    )


def embed_on_ground_plane(est: Trajectory, T_w0: np.ndarray) -> Trajectory:
    """A planar estimate in SE(3) on the ground plane of a 3-D first pose.

    ``T_w(k) = T_w0 @ inv(L(E_0)) @ L(E_k)``, L the z = 0 lift: the estimate starts at the
    ground-truth pose ``T_w0`` and moves in that body's x-y plane, as a planar method's
    output is written (and scored) against 3-D ground truth. RTE/RRE and aligned ATE do not
    depend on ``T_w0``; unaligned positions and plots do.

    Args:
        est: (N,) trajectory, SE(2) or flat SE(3) poses.
        T_w0: (4, 4) ground-truth pose of the first associated frame.
    """
    L = se2_to_se3(est.poses) if est.is_se2 else est.poses
    return Trajectory(est.stamps, T_w0 @ np.linalg.inv(L[0]) @ L, est.frame_ids)


def _looks_planar(P: np.ndarray) -> bool:
    """Body poses with z up moving in the ground plane: rotation z axes near world z and
    vertical motion under 20 % of horizontal motion. Camera-frame KITTI poses fail this."""
    up = float(np.mean(P[:, 2, 2]))
    steps = np.diff(P[:, :3, 3], axis=0)
    horiz = float(np.sum(np.linalg.norm(steps[:, :2], axis=-1)))
    vert = float(np.sum(np.abs(steps[:, 2])))
    return up > 0.95 and vert <= 0.2 * max(horiz, 1e-12)


@dataclass(frozen=True)
class EvalResult:
    """All the paper's numbers for one estimate against ground truth.

    Attributes:
        n_gt, n_est, n_matched: poses in ground truth, estimate, and associated pairs.
        association: "index", "frame" or "time"; max_dt: largest pair time difference, s.
        gt_length_m: ground-truth path length over the associated poses, metres.
        protocol: :data:`PROTOCOL_3D` (the primary figures are SE(3) against 3-D ground
            truth, a planar estimate embedded on its first frame's ground plane) or
            :data:`PROTOCOL_PLANAR_GT` (the ground truth lies in the plane: primary = planar).
        planar: whether the SE(2) ("planar") metrics were computed.
        lengths_m: segment lengths used for RTE/RRE; lengths_source: "kitti" (100..800 m),
            "user" (given), or "auto-short" (path shorter than :data:`SHORT_PATH_M`, see
            :func:`short_lengths`).
        scale_first: the "scaled by the first metres of ground truth" step, or None.
        rte3d, rte2d: KITTI-protocol relative errors in SE(3) and (if planar) SE(2).
        camera_frame: whether ``rte3d`` was computed on camera poses (``T_body_cam`` given).
        embedded: whether the (planar) estimate was embedded on the ground plane of the first
            ground-truth pose for the 3-D figures (:func:`embed_on_ground_plane`).
        ate_se3, ate_sim3, ate_se2, ate_sim2: absolute errors after each alignment.
        log2_ate_se3_sim3, log2_ate_se2_sim2: ``log2(ATE_rigid / ATE_sim)`` of the mean ATE
            (the paper's ATE is the mean translation error).
        scale_drift: D_scale and its segments.
        notes: plain-language remarks: lengths dropped or substituted, frames, infinities.
        gt, est: the associated (and scaled) trajectories that were evaluated.
    """

    n_gt: int
    n_est: int
    n_matched: int
    association: str
    max_dt: float
    gt_length_m: float
    protocol: str
    planar: bool
    lengths_m: tuple[float, ...]
    lengths_source: str
    scale_first: ScaleFirstResult | None
    rte3d: RteRreResult
    rte2d: RteRreResult | None
    camera_frame: bool
    embedded: bool
    ate_se3: AteResult
    ate_sim3: AteResult
    ate_se2: AteResult | None
    ate_sim2: AteResult | None
    log2_ate_se3_sim3: float
    log2_ate_se2_sim2: float | None
    scale_drift: ScaleDriftResult
    notes: tuple[str, ...] = ()
    path_ratio: float | None = None  # estimated path length / ground truth's
    heading_gt_deg: float | None = None  # accumulated heading change, first to last pose
    heading_est_deg: float | None = None
    gt: Trajectory | None = field(default=None, repr=False, compare=False)
    est: Trajectory | None = field(default=None, repr=False, compare=False)

    @property
    def rte(self) -> float:
        """3-D RTE, percent."""
        return self.rte3d.rte_pct

    @property
    def rre(self) -> float:
        """3-D RRE, degrees per 100 m."""
        return self.rte3d.rre_deg_per_100m

    def row(self) -> dict:
        """The paper's table columns (keys of :data:`COLUMNS`); None where not computed,
        D_scale None when infinite (see notes)."""
        ds = self.scale_drift.d_scale
        return {
            "rte_pct": self.rte3d.rte_pct,
            "rre_deg_per_100m": self.rte3d.rre_deg_per_100m,
            "rte2d_pct": self.rte2d.rte_pct if self.rte2d else None,
            "rre2d_deg_per_100m": self.rte2d.rre_deg_per_100m if self.rte2d else None,
            "ate_se3_rmse_m": self.ate_se3.rmse,
            "ate_se3_mean_m": self.ate_se3.mean,
            "ate_sim3_rmse_m": self.ate_sim3.rmse,
            "ate_sim3_mean_m": self.ate_sim3.mean,
            "ate_se2_rmse_m": self.ate_se2.rmse if self.ate_se2 else None,
            "ate_se2_mean_m": self.ate_se2.mean if self.ate_se2 else None,
            "log2_se3_sim3": self.log2_ate_se3_sim3,
            "d_scale": ds if np.isfinite(ds) else None,
            "scale": self.scale_first.scale if self.scale_first else None,
            "path_ratio": self.path_ratio,
            "heading_err_deg": None if self.heading_est_deg is None else self.heading_est_deg - self.heading_gt_deg,
            "n_matched": self.n_matched,
            "lengths_m": _lengths_text(self.lengths_m),
        }

    def protocol_text(self) -> str:
        """One line saying what the primary and the planar columns were computed against."""
        lengths = f"segments of {_lengths_text(self.lengths_m)} m of path every {self.rte3d.step} frames"
        lengths += ", on camera poses" if self.camera_frame else ", on body poses"
        if self.protocol == PROTOCOL_3D:
            embedded = "; the planar estimate embedded on the first frame's ground plane" if self.embedded else ""
            main = f"RTE/RRE/ATE SE3: KITTI devkit in SE(3) against the 3-D ground truth ({lengths}{embedded})"
        else:
            main = (
                f"RTE/RRE/ATE SE3: KITTI devkit ({lengths}); the ground truth is planar, so they equal the planar ones"
            )
        return main + ("; planar: SE(2) in the ground plane" if self.planar else "")

    def to_dict(self) -> dict:
        """Everything but the per-pose arrays, JSON-serialisable (non-finite -> None)."""

        def opt(x):
            return None if x is None else x.to_dict()

        out = {
            "row": self.row(),
            "n_gt": self.n_gt,
            "n_est": self.n_est,
            "n_matched": self.n_matched,
            "association": self.association,
            "max_dt_s": self.max_dt,
            "gt_length_m": self.gt_length_m,
            "protocol": self.protocol,
            "protocol_text": self.protocol_text(),
            "planar": self.planar,
            "lengths_m": list(self.lengths_m),
            "lengths_source": self.lengths_source,
            "scale_first": opt(self.scale_first),
            "rte3d": self.rte3d.to_dict(),
            "rte2d": opt(self.rte2d),
            "rte3d_camera_frame": self.camera_frame,
            "embedded_on_ground_plane": self.embedded,
            "ate_se3": self.ate_se3.to_dict(),
            "ate_sim3": self.ate_sim3.to_dict(),
            "ate_se2": opt(self.ate_se2),
            "ate_sim2": opt(self.ate_sim2),
            "log2_ate_se3_sim3": self.log2_ate_se3_sim3,
            "log2_ate_se2_sim2": self.log2_ate_se2_sim2,
            "scale_drift": self.scale_drift.to_dict(),
            "path_ratio": self.path_ratio,
            "heading_gt_deg": self.heading_gt_deg,
            "heading_est_deg": self.heading_est_deg,
            "notes": list(self.notes),
        }
        return _finite(out)


def _finite(x):
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _lengths_text(lengths: Sequence[float]) -> str:
    return ",".join(f"{v:g}" for v in lengths)


def evaluate(
    gt: Trajectory | np.ndarray,
    est: Trajectory | np.ndarray,
    *,
    associate: Association | str = Association.INDEX,
    tol: float = 0.01,
    planar: bool | None = None,
    scale_first_m: float | None = None,
    lengths: Sequence[float] | None = None,
    step: int = 10,
    dscale_segment_m: float = 10.0,
    T_body_cam: np.ndarray | None = None,
) -> EvalResult:
    """Every metric of the paper for one estimate.

    Args:
        gt, est: body-pose trajectories, SE(2) (N, 3, 3) or SE(3) (N, 4, 4) (SE(2) is
            lifted to z = 0). Camera-frame poses (KITTI ground truth) must be converted
            with :func:`bevfg.geometry.camera_to_body` first for the planar metrics.
        associate: ``"index"`` (equal lengths), ``"frame"`` (the estimate's ``frame_ids``
            among the ground truth's) or ``"time"`` (stamps within ``tol`` s).
        planar: compute the SE(2) metrics (RTE2D/RRE2D, ATE SE2/Sim2). None: yes when either
            input is SE(2) or the ground truth looks like planar body poses (z up).
        scale_first_m: scale the estimate by the first this many metres of ground truth
            before all metrics (the paper's ** rows use 10).
        lengths: RTE/RRE segment lengths, metres. None: KITTI's 100..800 m, those that fit
            the path; for a path under :data:`SHORT_PATH_M`, :func:`short_lengths` of it.
            Given: those that fit are used, the rest are named in ``notes``.
        step: segment start spacing for RTE/RRE, frames.
        dscale_segment_m: D_scale segment length, metres (shortened to a round tenth of the
            path, with a note, when the path is under two segments long).
        T_body_cam: (4, 4) mount of the camera whose poses the devkit would score (KITTI:
            camera 0). Given, the 3-D RTE/RRE are computed on the camera poses
            ``inv(T_bc) T_wb T_bc`` of both trajectories, as the devkit scores KITTI's camera-0
            files (segments from the camera's path); None: on the body poses. ATE, D_scale and
            the planar figures are always on body poses.
    Raises:
        EvalError: bad input (mismatch, NaN, no overlap) or a ground truth too short for
            any segment.
    """
    assoc = _associate(gt, est, by=associate, tol=tol)
    gt_a, notes = assoc.gt, []
    if assoc.n_matched < assoc.n_est:
        notes.append(f"{assoc.n_est - assoc.n_matched} of {assoc.n_est} estimate poses had no ground-truth match")
    est_a, scale_first = _scale_first(gt_a, assoc.est, scale_first_m, notes)
    P_gt = as_poses(gt_a, "ground truth")
    gt_len = float(path_dist(P_gt[:, :3, 3])[-1])
    planar = _planar(planar, gt_a, est_a, P_gt, notes)
    protocol = PROTOCOL_PLANAR_GT if is_flat(P_gt) else PROTOCOL_3D
    est_2d = est_a  # the planar figures project the estimate as given onto the world's ground plane
    embedded = protocol == PROTOCOL_3D and is_flat(as_poses(est_a, "estimate"))
    if embedded:
        est_a = embed_on_ground_plane(est_a, P_gt[0])
    source, L = _segment_lengths(lengths, gt_len, notes)
    r3, r2 = _relative_errors(gt_a, (est_a, est_2d), L, step, planar, T_body_cam, notes)
    a_se3, a_sim3, a_se2, a_sim2 = _absolute_errors(gt_a, (est_a, est_2d), planar)
    sd = _scale_drift(gt_a, est_a, dscale_segment_m, gt_len, notes)
    ratio, heading_gt, heading_est = path_and_heading(P_gt, as_poses(est_a, "estimate"))
    return EvalResult(
        n_gt=assoc.n_gt,
        n_est=assoc.n_est,
        n_matched=assoc.n_matched,
        association=assoc.method.value,
        max_dt=assoc.max_dt,
        gt_length_m=gt_len,
        protocol=protocol,
        planar=bool(planar),
        lengths_m=r3.lengths_used,
        lengths_source=source,
        scale_first=scale_first,
        rte3d=r3,
        rte2d=r2,
        camera_frame=T_body_cam is not None,
        embedded=embedded,
        ate_se3=a_se3,
        ate_sim3=a_sim3,
        ate_se2=a_se2,
        ate_sim2=a_sim2,
        log2_ate_se3_sim3=log2_ratio(a_se3.mean, a_sim3.mean),
        log2_ate_se2_sim2=log2_ratio(a_se2.mean, a_sim2.mean) if planar else None,
        scale_drift=sd,
        notes=tuple(notes),
        path_ratio=ratio,
        heading_gt_deg=heading_gt,
        heading_est_deg=heading_est,
        gt=gt_a,
        est=est_a,
    )


def _scale_first(
    gt: Trajectory, est: Trajectory, first_m: float | None, notes: list[str]
) -> tuple[Trajectory, ScaleFirstResult | None]:
    """(the estimate scaled by the first ``first_m`` metres of ground truth, the step), or
    the estimate as given and None when ``first_m`` is None."""
    if first_m is None:
        return est, None
    scale_first = scale_by_first_m(gt, est, first_m=first_m)
    notes.append(f"estimate scaled by {scale_first.scale:.6g} (first {first_m:g} m of ground truth)")
    return scale_first.est, scale_first


def _planar(planar: bool | None, gt: Trajectory, est: Trajectory, P_gt: np.ndarray, notes: list[str]) -> bool:
    """Whether to compute the SE(2) metrics: as asked, or (None) when either input is SE(2)
    or the ground truth ``P_gt`` (N, 4, 4) looks like planar z-up body poses."""
    if planar is None:
        planar = is_se2(gt) or is_se2(est) or _looks_planar(P_gt)
        if not planar:
            notes.append("planar metrics skipped: ground truth is not planar z-up body poses (camera frame?)")
    elif planar and not (is_se2(gt) or _looks_planar(P_gt)):
        notes.append("planar metrics requested but the ground truth does not look like z-up body poses")
    return planar


def _segment_lengths(lengths: Sequence[float] | None, gt_len: float, notes: list[str]) -> tuple[str, tuple[float, ...]]:
    """(lengths_source, RTE/RRE segment lengths in metres): the user's, KITTI's 100..800 m,
    or :func:`short_lengths` of a path shorter than :data:`SHORT_PATH_M`."""
    if lengths is not None:
        return "user", tuple(float(v) for v in lengths)
    if gt_len < SHORT_PATH_M:
        L = short_lengths(gt_len)
        notes.append(
            f"path {gt_len:.1f} m is shorter than {SHORT_PATH_M:g} m: RTE/RRE over {_lengths_text(L)} m segments "
            "instead of KITTI's 100..800 m"
        )
        return "auto-short", L
    return "kitti", KITTI_LENGTHS


def _relative_errors(
    gt: Trajectory,
    ests: tuple[Trajectory, Trajectory],
    L: tuple[float, ...],
    step: int,
    planar: bool,
    T_body_cam: np.ndarray | None,
    notes: list[str],
) -> tuple[RteRreResult, RteRreResult | None]:
    """(RTE/RRE in SE(3) of ``ests[0]`` (on camera poses when ``T_body_cam`` is given), in SE(2) of
    ``ests[1]`` when ``planar`` else None); lengths that fit no segment noted."""
    est, est_2d = ests
    if T_body_cam is None:
        r3 = rte_rre(gt, est, lengths=L, step=step)
    else:
        T_bc = np.asarray(T_body_cam, dtype=np.float64)
        cam = [np.linalg.inv(T_bc) @ as_poses(x, name) @ T_bc for x, name in ((gt, "ground truth"), (est, "estimate"))]
        r3 = rte_rre(cam[0], cam[1], lengths=L, step=step)
    r2 = rte_rre(gt, est_2d, lengths=L, step=step, planar=True) if planar else None
    if r3.lengths_skipped:
        notes.append(
            f"segment lengths {_lengths_text(r3.lengths_skipped)} m do not fit the path: "
            f"RTE/RRE over {_lengths_text(r3.lengths_used)} m only"
        )
    return r3, r2


def _absolute_errors(
    gt: Trajectory, ests: tuple[Trajectory, Trajectory], planar: bool
) -> tuple[AteResult, AteResult, AteResult | None, AteResult | None]:
    """ATE of ``ests[0]`` after SE(3), Sim(3) and, when ``planar``, of ``ests[1]`` after SE(2),
    Sim(2) alignment (else None)."""
    est, est_2d = ests
    a_se3, a_sim3 = ate(gt, est, align=Align.SE3), ate(gt, est, align=Align.SIM3)
    a_se2 = ate(gt, est_2d, align=Align.SE2) if planar else None
    a_sim2 = ate(gt, est_2d, align=Align.SIM2) if planar else None
    return a_se3, a_sim3, a_se2, a_sim2


def _scale_drift(
    gt: Trajectory, est: Trajectory, segment_m: float, gt_len: float, notes: list[str]
) -> ScaleDriftResult:
    """D_scale over ``segment_m`` segments, shortened to a round tenth of a path under two
    segments long (noted); an infinite D_scale is noted."""
    seg = float(segment_m)
    if gt_len < 2 * seg:
        seg = _nice_step(gt_len / 10.0) if gt_len > 0 else seg
        notes.append(f"path {gt_len:.1f} m is under two D_scale segments: segment {seg:g} m instead")
    sd = scale_drift(gt, est, segment_m=seg)
    if not np.isfinite(sd.d_scale):
        notes.append("D_scale is infinite: the estimate does not move over some segment")
    return sd
