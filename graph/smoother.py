"""Sliding-window Pose2 smoother over X(k): visual edges, wheel and gyro factors, fixed-lag + batch.

The graph, built in the order of GTSAM's own examples:

1. a prior on the first pose (``prior_sigma``);
2. for each new frame k, up to K visual ``BetweenFactorPose2(X(i), X(k), T_ik)`` to frames
   still in the window, each wrapped in a robust kernel (Huber/Cauchy) on its whitened
   residual;
3. optionally a wheel ``BetweenFactorPose2(X(p), X(k))`` from the previous frame p and a
   gyro yaw constraint (see below);
4. a constant-velocity bridge with a large covariance when nothing else ties frame k to
   the window (a warning says so), so the system is never singular;
5. the new factors go to GTSAM's fixed-lag smoother (iSAM2 or batch LM over the window),
   which marginalises frames older than the window;
6. at the end, :meth:`batch` re-solves all factors of the sequence with
   Levenberg-Marquardt, starting from the fixed-lag estimates.

Gyro yaw constraints. ``bias_model: none | allowance`` use a ``BetweenFactorPose2`` with
measurement ``Pose2(0, 0, dtheta)`` and sigmas ``(1e3 m, 1e3 m, sigma_theta)``: a standard
C++ factor (fast, no Python callback), whose theta residual is exactly
``wrap(theta_k - theta_p - dtheta)`` and whose x/y rows carry an information of 1e-6 / m^2,
negligible beside any visual or wheel edge. ``bias_model: state`` needs the bias in the
residual, which no built-in Pose2 factor has, so it is a ``gtsam.CustomFactor`` on
``(X(p), X(k), B(k))`` with residual ``wrap(theta_k - theta_p - (dtheta - b_k dt))``; the
scalar bias states ``B(k)`` form a random walk (``BetweenFactorDouble``) with a prior on
the first one. Wheel odometry with ``scale_model: state`` is likewise a CustomFactor on
``(X(p), X(k), S)`` with one scale state ``S`` for the sequence (re-stamped every frame so
the fixed-lag smoother never marginalises it). A ``BetweenFactorRot2`` on auxiliary rotation keys would need its own
Pose2-Rot2 link factor and bias handling all the same, so it buys nothing here.

The fixed-lag smoother's clock is the number of frames added so far (not the frame id
nor the timestamp): the window always holds the last ``window`` frames, whatever gaps
there are in the frame ids or the stamps.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, S, X

from bevfg.geometry import se2, se2_exp, se2_inverse, se2_log, se2_xyt, wrap_angle
from bevfg.types import RelativePose, Trajectory
from graph.config import BiasModel, GraphConfig, RobustKernel, ScaleModel, SmootherKind
from graph.errors import GraphInputError
from graph.measurements import GyroIncrement, WheelIncrement

__all__ = ["EdgeRecord", "SlidingWindowSmoother", "SmootherStats"]

log = logging.getLogger(__name__)

#: Sigma (m) of the x/y rows of a rotation-only gyro constraint.
_GYRO_XY_SIGMA = 1e3
#: Tolerance on |R^T R - I| and on the last row of a measured SE(2) matrix.
_RIGID_TOL = 1e-6


@dataclass
class SmootherStats:
    """Counts of what the smoother did with its input (all ints)."""

    frames: int = 0
    visual_edges: int = 0  # visual factors added
    wheel_factors: int = 0
    gyro_factors: int = 0
    rejected_nonfinite: int = 0  # NaN/inf in a T_ij, covariance or increment
    rejected_not_ok: int = 0  # RelativePose.ok is False
    rejected_bad_pose: int = 0  # T_ij is not an SE(2) matrix
    rejected_bad_cov: int = 0  # covariance not symmetric positive definite
    rejected_index: int = 0  # edge not ending at the new frame, or i >= j
    rejected_outside_window: int = 0  # edge to a frame not (or no longer) in the window
    dropped_over_k: int = 0  # valid edges beyond the K most recent
    ignored_by_config: int = 0  # measurements of a sensor switched off in ``sensors``
    frame_gaps: int = 0  # frame id jumped by more than one
    bad_stamps: int = 0  # stamp not after the previous frame's (duplicate or backwards)
    wheel_bridged: int = 0  # frames tied to the window by the wheel increment only
    velocity_bridged: int = 0  # frames tied by a constant-velocity bridge (large covariance)
    raw_fallbacks: int = 0  # raw-chain steps without the consecutive visual edge

    @property
    def rejected(self) -> int:
        """All rejected measurements."""
        return (
            self.rejected_nonfinite
            + self.rejected_not_ok
            + self.rejected_bad_pose
            + self.rejected_bad_cov
            + self.rejected_index
            + self.rejected_outside_window
        )

    @property
    def bridged(self) -> int:
        """Frames with no usable visual edge (wheel or constant-velocity bridge)."""
        return self.wheel_bridged + self.velocity_bridged


@dataclass(frozen=True)
class EdgeRecord:
    """What happened to one measurement (one row of ``edges.csv``).

    Attributes:
        i, j: frame ids.
        kind: "visual", "wheel", "gyro", "bridge" or "prior".
        status: "used" or "rejected".
        reason: why it was rejected, or "" when used.
    """

    i: int
    j: int
    kind: str
    status: str
    reason: str = ""


def _is_se2(T: np.ndarray) -> bool:
    if T.shape != (3, 3):
        return False
    R = T[:2, :2]
    return (
        np.abs(R.T @ R - np.eye(2)).max() < _RIGID_TOL
        and np.linalg.det(R) > 0
        and np.abs(T[2] - (0.0, 0.0, 1.0)).max() < _RIGID_TOL
    )


def _pose2(T: np.ndarray) -> gtsam.Pose2:
    x, y, th = se2_xyt(T)
    return gtsam.Pose2(float(x), float(y), float(th))


def _matrix(p: gtsam.Pose2) -> np.ndarray:
    return se2(p.x(), p.y(), p.theta())


def _spd(cov: np.ndarray) -> np.ndarray | None:
    """Symmetrised covariance if it is positive definite, else None."""
    cov = 0.5 * (cov + cov.T)
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None
    return cov


def _gyro_bias_factor(noise, keys: Sequence[int], dtheta: float, dt: float) -> gtsam.CustomFactor:
    """Residual wrap(theta_j - theta_i - (dtheta - b dt)) on (X(i), X(j), B(j)).

    The gyro measures ``dtheta = (theta_j - theta_i) + b dt + noise``; Pose2's local
    (right) perturbation moves theta by the third tangent component, hence the Jacobians.
    """
    Hi, Hj, Hb = np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([[dt]])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        ki, kj, kb = this.keys()
        th_i = values.atPose2(ki).theta()
        th_j = values.atPose2(kj).theta()
        b = values.atDouble(kb)
        if H is not None:
            H[0], H[1], H[2] = Hi, Hj, Hb
        return np.array([float(wrap_angle(th_j - th_i - dtheta + b * dt))])

    return gtsam.CustomFactor(noise, list(keys), error)


def _wheel_scale_factor(noise, keys: Sequence[int], T_meas: np.ndarray) -> gtsam.CustomFactor:
    """Wheel between factor with a scale state: on (X(i), X(j), S), wheel distance = (1 + s) x true.

    Residual ``Log(M(s)^-1 X_i^-1 X_j)`` with ``M(s) = (R_meas, t_meas / (1 + s))``; the pose
    Jacobians are those of a BetweenFactorPose2, the scale one is a central difference.
    """
    x, y, th = (float(v) for v in se2_xyt(T_meas))

    def residual(D: gtsam.Pose2, s: float) -> tuple[np.ndarray, gtsam.Pose2]:
        E = gtsam.Pose2(x / (1.0 + s), y / (1.0 + s), th).between(D)
        return gtsam.Pose2.Logmap(E), E

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        ki, kj, ks = this.keys()
        Xi, Xj, s = values.atPose2(ki), values.atPose2(kj), values.atDouble(ks)
        D = Xi.between(Xj)
        e, E = residual(D, s)
        if H is not None:
            J = gtsam.Pose2.LogmapDerivative(E)
            H[0] = -J @ D.inverse().AdjointMap()
            H[1] = J
            h = 1e-6
            H[2] = ((residual(D, s + h)[0] - residual(D, s - h)[0]) / (2 * h)).reshape(3, 1)
        return e

    return gtsam.CustomFactor(noise, list(keys), error)


class SlidingWindowSmoother:
    """Causal fixed-lag Pose2 smoother plus an offline batch solve over the same factors.

    Args:
        cfg: the graph settings.
        T_w0: (3, 3) SE(2) world pose of the first frame (identity by default).

    Call :meth:`add_frame` once per frame in increasing frame id; read the outputs with
    :meth:`raw_chain`, :meth:`online`, :meth:`smoothed`, :meth:`batch` and
    :meth:`marginal_covariance`; :attr:`stats` counts rejected and bridged measurements
    and :attr:`events` holds the warnings issued.
    """

    def __init__(self, cfg: GraphConfig | None = None, T_w0: np.ndarray | None = None):
        self.cfg = cfg if cfg is not None else GraphConfig()
        self.T_w0 = np.eye(3) if T_w0 is None else np.asarray(T_w0, dtype=np.float64)
        if not _is_se2(self.T_w0):
            raise GraphInputError(f"T_w0 must be a (3, 3) SE(2) matrix, got\n{self.T_w0}")
        lag = float(self.cfg.window - 1)
        if self.cfg.smoother is SmootherKind.INCREMENTAL:
            params = gtsam.ISAM2Params()
            params.setRelinearizeThreshold(self.cfg.relinearize_threshold)
            params.relinearizeSkip = 1
            self._fls = gtsam.IncrementalFixedLagSmoother(lag, params)
        else:
            self._fls = gtsam.BatchFixedLagSmoother(lag, gtsam.LevenbergMarquardtParams())
        self._lag = lag
        self._ids: list[int] = []  # frame ids in order added
        self._stamps: list[float] = []
        self._seq: dict[int, int] = {}  # frame id -> smoother clock (order added)
        self._window: deque[int] = deque()  # frame ids whose X(k) is in the smoother
        self._bias_window: deque[int] = deque()  # frame ids whose B(k) is in the smoother
        self._raw: dict[int, np.ndarray] = {}
        self._online: dict[int, np.ndarray] = {}
        self._final: dict[int, np.ndarray] = {}  # estimate when the frame left the window
        self._final_bias: dict[int, float] = {}
        self._cov_online: dict[int, np.ndarray] = {}
        self._cov_final: dict[int, np.ndarray] = {}
        self._all = gtsam.NonlinearFactorGraph()  # every factor, for the batch solve
        self._batch: tuple[int, gtsam.Values] | None = None
        self._batch_marginals: tuple[int, gtsam.Marginals] | None = None
        self._stats = SmootherStats()
        self.events: list[str] = []
        self.edges: list[EdgeRecord] = []
        self._pending_stamp = 0.0  # stamp of the frame being added
        self._prev_stamp_bad = False  # the previous frame's stamp was not after its predecessor's
        self._has_scale = False  # the wheel scale state S(0) exists

    # ------------------------------------------------------------------ bookkeeping

    @property
    def stats(self) -> SmootherStats:
        """A snapshot of the counters."""
        return dataclasses.replace(self._stats)

    @property
    def frame_ids(self) -> np.ndarray:
        """(N,) frame ids added so far."""
        return np.asarray(self._ids, dtype=np.int64)

    def window_ids(self) -> list[int]:
        """Frame ids currently in the fixed-lag window (oldest first)."""
        return list(self._window)

    def _warn(self, message: str) -> None:
        self.events.append(message)
        log.warning(message)

    def _record(self, i: int, j: int, kind: str, reason: str = "") -> None:
        self.edges.append(EdgeRecord(int(i), int(j), kind, "rejected" if reason else "used", reason))

    def _estimate(self, k: int) -> np.ndarray:
        """(3, 3) current estimate of a frame in the window."""
        return _matrix(self._fls.calculateEstimatePose2(X(k)))

    def _current(self, k: int) -> np.ndarray:
        """(3, 3) latest estimate of any frame: in the window, else when it left it."""
        return self._final[k] if k in self._final else self._estimate(k)

    # ------------------------------------------------------------------ noise models

    def _visual_noise(self, e: RelativePose) -> gtsam.noiseModel.Base | tuple[str, str]:
        """The edge's noise model, or (counter name, reason) when its covariance is unusable."""
        vc = self.cfg.visual
        if e.cov is not None:
            cov = np.asarray(e.cov, dtype=np.float64)
            if cov.shape != (3, 3):
                return "rejected_bad_cov", f"covariance has shape {cov.shape}, expected (3, 3)"
            if not np.all(np.isfinite(cov)):
                return "rejected_nonfinite", "non-finite covariance"
        cov = _spd(self._edge_cov(e))
        if cov is None:
            return "rejected_bad_cov", "covariance is not positive definite"
        gaussian = gtsam.noiseModel.Gaussian.Covariance(cov)
        if vc.kernel is RobustKernel.HUBER:
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(vc.kernel_param), gaussian)
        if vc.kernel is RobustKernel.CAUCHY:
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(vc.kernel_param), gaussian)
        return gaussian

    # ------------------------------------------------------------------ validation

    def _check_visual(self, k: int, n: int, edges: Iterable[RelativePose]) -> list[tuple[RelativePose, object]]:
        """Valid visual edges into frame k with their noise models, most recent first, at most K."""
        st = self._stats
        good: dict[int, tuple[RelativePose, object]] = {}
        for e in edges:
            i, j = int(e.i), int(e.j)
            reason = ""
            T = np.asarray(e.T_ij, dtype=np.float64)
            if not self.cfg.sensors.visual:
                st.ignored_by_config += 1
                self._record(i, j, "visual", "visual edges switched off (sensors.visual)")
                continue
            if j != k or i >= j:
                st.rejected_index += 1
                reason = f"edge ({i}, {j}) does not end at the new frame {k} from an earlier frame"
            elif i not in self._seq:
                st.rejected_index += 1
                reason = f"edge ({i}, {j}) starts at frame {i}, which was never added"
            elif i not in self._window or self._seq[i] < n - self._lag:
                st.rejected_outside_window += 1
                reason = f"edge ({i}, {j}) starts at frame {i}, outside the {self.cfg.window}-frame window"
            elif T.shape != (3, 3) or not np.all(np.isfinite(T)):
                st.rejected_nonfinite += 1
                reason = f"edge ({i}, {j}): non-finite or malformed T_ij"
            elif not e.ok:
                st.rejected_not_ok += 1
                reason = f"edge ({i}, {j}): front end flagged it degenerate (ok=False)"
            elif not _is_se2(T):
                st.rejected_bad_pose += 1
                reason = f"edge ({i}, {j}): T_ij is not an SE(2) matrix"
            elif i in good:
                st.rejected_index += 1
                reason = f"edge ({i}, {j}) given twice; the first one is used"
            if not reason:
                noise = self._visual_noise(e)
                if isinstance(noise, tuple):
                    counter, why = noise
                    setattr(st, counter, getattr(st, counter) + 1)
                    reason = f"edge ({i}, {j}): {why}"
            if reason:
                self._warn(f"frame {k}: rejected visual {reason}")
                self._record(i, j, "visual", reason)
                continue
            good[i] = (e, noise)
        ordered = [good[i] for i in sorted(good, reverse=True)]
        K = self.cfg.max_visual_edges
        for e, _ in ordered[K:]:
            st.dropped_over_k += 1
            self._record(e.i, e.j, "visual", f"beyond the K={K} most recent edges")
        return ordered[:K]

    def _check_wheel(self, k: int, kp: int, wheel: WheelIncrement | None, stamp_ok: bool) -> WheelIncrement | None:
        if wheel is None:
            return None
        reason = ""
        T, cov = np.asarray(wheel.T_ij, dtype=np.float64), np.asarray(wheel.cov, dtype=np.float64)
        if T.shape != (3, 3) or cov.shape != (3, 3) or not (np.all(np.isfinite(T)) and np.all(np.isfinite(cov))):
            self._stats.rejected_nonfinite += 1
            reason = "non-finite or malformed wheel increment"
        elif not stamp_ok:
            self._stats.rejected_index += 1
            reason = "wheel interval next to a bad frame stamp is meaningless"
        elif not _is_se2(T):
            self._stats.rejected_bad_pose += 1
            reason = "wheel T_ij is not an SE(2) matrix"
        elif _spd(cov + np.diag(np.square(self.cfg.wheel.sigma_floor))) is None:
            self._stats.rejected_bad_cov += 1
            reason = "wheel covariance is not positive definite"
        if reason:
            self._warn(f"frame {k}: rejected {reason}")
            self._record(kp, k, "wheel", reason)
            return None
        return wheel

    def _check_gyro(self, k: int, kp: int, gyro: GyroIncrement | None, stamp_ok: bool) -> GyroIncrement | None:
        if gyro is None:
            return None
        if not self.cfg.sensors.gyro:
            self._stats.ignored_by_config += 1
            self._record(kp, k, "gyro", "gyro switched off (sensors.gyro)")
            return None
        reason = ""
        if not (np.isfinite(gyro.dtheta) and np.isfinite(gyro.var)):
            self._stats.rejected_nonfinite += 1
            reason = "non-finite gyro increment"
        elif gyro.var < 0:
            self._stats.rejected_bad_cov += 1
            reason = f"negative gyro variance {gyro.var}"
        elif not stamp_ok:
            self._stats.rejected_index += 1
            reason = "gyro interval next to a bad frame stamp is meaningless"
        if reason:
            self._warn(f"frame {k}: rejected {reason}")
            self._record(kp, k, "gyro", reason)
            return None
        return gyro

    # ------------------------------------------------------------------ main entry

    def _velocity_step(self, poses: dict[int, np.ndarray], k: int) -> np.ndarray:
        """Constant-velocity guess of T_{p k} from the last two frames of ``poses``."""
        if len(self._ids) < 2:
            return np.eye(3)
        kpp, kp = self._ids[-2], self._ids[-1]
        tpp, tp, t = self._stamps[-2], self._stamps[-1], self._pending_stamp
        last = se2_inverse(poses[kpp]) @ poses[kp]
        if tp > tpp and t > tp:
            ratio = (t - tp) / (tp - tpp)
        else:
            ratio = (k - kp) / (kp - kpp)
        return se2_exp(ratio * se2_log(last))

    def _consensus_guess(self, k: int, edges, wheel: WheelIncrement | None) -> np.ndarray:
        """Initial X(k): the visual prediction that most other predictions agree with.

        Each edge (i, k) predicts ``X(i) @ T_ik``; the wheel increment and a
        constant-velocity step vote too. A prediction's score is the number of voters
        within 3 sigma (whitened by the voter's covariance), ties broken by the sum of
        capped squared distances; so a gross outlier does not become the linearisation
        point, from which a redescending kernel (Cauchy) could not recover.
        """
        preds = [self._estimate(e.i) @ np.asarray(e.T_ij, dtype=np.float64) for e, _ in edges]
        if len(preds) == 1 and wheel is None:
            return preds[0]
        info = [np.linalg.inv(self._edge_cov(e)) for e, _ in edges]
        voters = list(zip(preds, info, strict=True))
        kp = self._ids[-1]
        if wheel is not None:
            cov = np.asarray(wheel.cov, dtype=np.float64) + np.diag(np.square(self.cfg.wheel.sigma_floor))
            voters.append((self._estimate(kp) @ np.asarray(wheel.T_ij, dtype=np.float64), np.linalg.inv(cov)))
        if len(self._ids) >= 2:
            T_cv = self._current(kp) @ self._velocity_step({f: self._current(f) for f in self._ids[-2:]}, k)
            voters.append((T_cv, np.diag(1.0 / np.square(self.cfg.bridge_sigma))))
        P = np.array(preds)  # (p, 3, 3)
        V = np.array([v for v, _ in voters])  # (v, 3, 3)
        W = np.array([w for _, w in voters])  # (v, 3, 3) information matrices
        r = se2_log(se2_inverse(V)[None] @ P[:, None])  # (p, v, 3) residual of each prediction
        d2 = np.einsum("pvi,vij,pvj->pv", r, W, r)  # (p, v) squared Mahalanobis distances
        inliers = np.sum(d2 < 9.0, axis=1)
        cost = np.minimum(d2, 9.0).sum(axis=1)
        best = min(range(len(preds)), key=lambda a: (-inliers[a], cost[a]))
        return preds[best]

    def _edge_cov(self, e: RelativePose) -> np.ndarray:
        vc = self.cfg.visual
        if e.cov is None:
            cov = np.diag((np.asarray(vc.default_sigma) * np.sqrt(max(e.j - e.i, 1))) ** 2)
        else:
            cov = vc.inflation * np.asarray(e.cov, dtype=np.float64)
        return cov + np.diag(np.square(vc.sigma_floor))

    def add_frame(
        self,
        k: int,
        t: float,
        visual: Sequence[RelativePose] = (),
        wheel: WheelIncrement | None = None,
        gyro: GyroIncrement | None = None,
    ) -> np.ndarray:
        """Add frame k and its measurements; return its online (causal) pose estimate.

        Args:
            k: frame id, larger than every id added before (gaps allowed).
            t: frame timestamp, s.
            visual: relative poses ``RelativePose(i, k, T_ik, cov)`` from earlier frames i.
            wheel: wheel increment from the previous frame's stamp to ``t``.
            gyro: gyro yaw increment over the same interval.
        Returns:
            (3, 3) SE(2) ``T_wk`` estimated with the measurements up to frame k.
        Raises:
            GraphInputError: ``k`` not larger than the previous id, or ``t`` not finite.
        """
        k = int(k)
        t = float(t)
        if self._ids and k <= self._ids[-1]:
            raise GraphInputError(f"frame ids must increase: got {k} after {self._ids[-1]}")
        if not np.isfinite(t):
            raise GraphInputError(f"frame {k}: timestamp {t} is not finite")
        st = self._stats
        n = len(self._ids)  # the smoother clock of this frame
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = {X(k): float(n)}
        self._pending_stamp = t

        if n == 0:
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(self.cfg.prior_sigma, dtype=np.float64))
            graph.add(gtsam.PriorFactorPose2(X(k), _pose2(self.T_w0), prior))
            self._record(k, k, "prior")
            for e in visual:
                st.rejected_index += 1
                self._record(e.i, e.j, "visual", "the first frame cannot have edges")
            if wheel is not None or gyro is not None:
                self._record(k, k, "wheel/gyro", "the first frame has no previous frame")
            self._raw[k] = self.T_w0.copy()
            init = self.T_w0
        else:
            kp, tp = self._ids[-1], self._stamps[-1]
            # A stamp not after its predecessor's makes the wheel/gyro intervals on both
            # sides of it meaningless (either stamp may be the wrong one): ignore both.
            stamp_ok = t > tp and not self._prev_stamp_bad
            if t <= tp:
                st.bad_stamps += 1
                self._warn(
                    f"frame {k}: timestamp {t:.6f} s is not after frame {kp}'s {tp:.6f} s; "
                    "the wheel/gyro increments into this frame and the next are ignored"
                )
            self._prev_stamp_bad = t <= tp
            if k != kp + 1:
                st.frame_gaps += 1
                self._warn(f"frame {k}: frames {kp + 1}..{k - 1} are missing (gap in frame ids)")
            # Frames leaving the window in this update: keep their final estimate.
            while self._window and self._seq[self._window[0]] < n - self._lag:
                f = self._window.popleft()
                self._final[f] = self._estimate(f)
                if self.cfg.record_covariance:
                    self._cov_final[f] = self._marginal(f)
            while self._bias_window and self._seq[self._bias_window[0]] < n - self._lag:
                f = self._bias_window.popleft()
                self._final_bias[f] = self._fls.calculateEstimateDouble(B(f))

            edges = self._check_visual(k, n, visual)
            wheel = self._check_wheel(k, kp, wheel, stamp_ok)
            gyro = self._check_gyro(k, kp, gyro, stamp_ok)

            for e, noise in edges:
                graph.add(gtsam.BetweenFactorPose2(X(e.i), X(k), _pose2(np.asarray(e.T_ij)), noise))
                self._record(e.i, k, "visual")
                st.visual_edges += 1
            init = self._consensus_guess(k, edges, wheel) if edges else None
            use_wheel = wheel is not None and (
                self.cfg.sensors.wheel or (not edges and self.cfg.sensors.wheel_bridges_gaps)
            )
            if wheel is not None and not use_wheel:
                st.ignored_by_config += 1
                self._record(kp, k, "wheel", "wheel switched off (sensors.wheel)")
            if use_wheel:
                cov = _spd(np.asarray(wheel.cov, dtype=np.float64) + np.diag(np.square(self.cfg.wheel.sigma_floor)))
                noise = gtsam.noiseModel.Gaussian.Covariance(cov)
                if self.cfg.wheel.scale_model is ScaleModel.STATE:
                    if not self._has_scale:
                        sig = gtsam.noiseModel.Isotropic.Sigma(1, self.cfg.wheel.scale_error)
                        graph.add(gtsam.PriorFactorDouble(S(0), 0.0, sig))
                        values.insert(S(0), 0.0)
                        self._has_scale = True
                    graph.add(_wheel_scale_factor(noise, [X(kp), X(k), S(0)], np.asarray(wheel.T_ij)))
                else:
                    graph.add(gtsam.BetweenFactorPose2(X(kp), X(k), _pose2(np.asarray(wheel.T_ij)), noise))
                self._record(kp, k, "wheel")
                st.wheel_factors += 1
                if not edges and self.cfg.sensors.visual:
                    st.wheel_bridged += 1
                    self._warn(f"frame {k}: no usable visual edge; tied to frame {kp} by wheel odometry only")
                if init is None:
                    init = self._estimate(kp) @ np.asarray(wheel.T_ij, dtype=np.float64)
            if not edges and not use_wheel:
                T_pk = self._velocity_step({f: self._current(f) for f in self._ids[-2:]}, k)
                sig = np.asarray(self.cfg.bridge_sigma) * np.sqrt(k - kp)
                graph.add(gtsam.BetweenFactorPose2(X(kp), X(k), _pose2(T_pk), gtsam.noiseModel.Diagonal.Sigmas(sig)))
                self._record(kp, k, "bridge", "")
                st.velocity_bridged += 1
                self._warn(
                    f"frame {k}: no usable visual edge and no wheel increment; bridged from frame {kp} "
                    f"with a constant-velocity guess (sigmas {', '.join(f'{x:.3g}' for x in sig)})"
                )
                init = self._estimate(kp) @ T_pk
            if gyro is not None:
                self._add_gyro(graph, values, stamps, k, kp, n, gyro)
            self._raw[k] = self._raw_step(k, kp, edges, wheel)
        values.insert(X(k), _pose2(init))
        if self._has_scale:
            stamps[S(0)] = float(n)  # the one scale state never leaves the window
        self._fls.update(graph, values, stamps)
        self._all.push_back(graph)
        self._batch = None
        self._batch_marginals = None
        self._ids.append(k)
        self._stamps.append(t)
        self._seq[k] = n
        self._window.append(k)
        st.frames += 1
        est = self._estimate(k)
        self._online[k] = est
        if self.cfg.record_covariance:
            self._cov_online[k] = self._marginal(k)
        return est

    def _add_gyro(self, graph, values, stamps, k: int, kp: int, n: int, gyro: GyroIncrement) -> None:
        gc = self.cfg.gyro
        dt = gyro.t1 - gyro.t0 if gyro.t1 > gyro.t0 else self._pending_stamp - self._stamps[-1]
        sigma = float(np.sqrt(gyro.var + gc.sigma_floor**2))
        if gc.bias_model is BiasModel.STATE:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            graph.add(_gyro_bias_factor(noise, [X(kp), X(k), B(k)], gyro.dtheta, dt))
            if self._bias_window and self._seq[self._bias_window[-1]] >= n - self._lag:
                b_prev = self._bias_window[-1]
                dt_b = self._pending_stamp - self._stamps[self._seq[b_prev]]
                rw = gtsam.noiseModel.Isotropic.Sigma(1, gc.bias_random_walk * np.sqrt(max(dt_b, 1e-6)))
                graph.add(gtsam.BetweenFactorDouble(B(b_prev), B(k), 0.0, rw))
                b0 = self._fls.calculateEstimateDouble(B(b_prev))
            else:
                if self._final_bias:
                    self._warn(f"frame {k}: gyro bias chain restarted (no bias state left in the window)")
                graph.add(gtsam.PriorFactorDouble(B(k), 0.0, gtsam.noiseModel.Isotropic.Sigma(1, gc.bias_sigma)))
                b0 = 0.0
            values.insert(B(k), float(b0))
            stamps[B(k)] = float(n)
            self._bias_window.append(k)
        else:
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([_GYRO_XY_SIGMA, _GYRO_XY_SIGMA, sigma]))
            graph.add(gtsam.BetweenFactorPose2(X(kp), X(k), gtsam.Pose2(0.0, 0.0, float(gyro.dtheta)), noise))
        self._record(kp, k, "gyro")
        self._stats.gyro_factors += 1

    def _raw_step(self, k: int, kp: int, edges, wheel: WheelIncrement | None) -> np.ndarray:
        """Raw chain: the consecutive visual edge (the paper baseline), else a fallback."""
        for e, _ in edges:
            if e.i == kp:
                return self._raw[kp] @ np.asarray(e.T_ij, dtype=np.float64)
        self._stats.raw_fallbacks += 1
        if edges:  # the most recent skip edge
            e = edges[0][0]
            return self._raw[e.i] @ np.asarray(e.T_ij, dtype=np.float64)
        if wheel is not None:
            return self._raw[kp] @ np.asarray(wheel.T_ij, dtype=np.float64)
        return self._raw[kp] @ self._velocity_step(self._raw, k)

    # ------------------------------------------------------------------ outputs

    def _trajectory(self, poses: Iterable[np.ndarray]) -> Trajectory:
        P = np.array(list(poses)).reshape(-1, 3, 3)
        return Trajectory(np.asarray(self._stamps), P, np.asarray(self._ids, dtype=np.int64))

    def raw_chain(self) -> Trajectory:
        """Consecutive visual edges chained, no smoothing (the paper baseline).

        A frame without its consecutive edge uses the most recent skip edge, else the
        wheel increment, else a constant-velocity step (counted in ``stats.raw_fallbacks``).
        """
        return self._trajectory(self._raw[k] for k in self._ids)

    def online(self) -> Trajectory:
        """Each frame's estimate at the moment it was added (causal)."""
        return self._trajectory(self._online[k] for k in self._ids)

    def smoothed(self) -> Trajectory:
        """Fixed-lag output: each frame's estimate when it left the window, the window's at the end."""
        window = set(self._window)
        return self._trajectory(self._estimate(k) if k in window else self._final[k] for k in self._ids)

    def _batch_values(self) -> gtsam.Values:
        if self._batch is not None and self._batch[0] == len(self._ids):
            return self._batch[1]
        if not self._ids:
            raise GraphInputError("no frames added yet")
        init = gtsam.Values()
        window, bias_window = set(self._window), set(self._bias_window)
        for k in self._ids:
            init.insert(X(k), _pose2(self._estimate(k) if k in window else self._final[k]))
        for k in self._bias_window:
            init.insert(B(k), self._fls.calculateEstimateDouble(B(k)))
        for k, b in self._final_bias.items():
            if k not in bias_window:
                init.insert(B(k), b)
        if self._has_scale:
            init.insert(S(0), self._fls.calculateEstimateDouble(S(0)))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.cfg.batch_max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(self._all, init, params).optimize()
        self._batch = (len(self._ids), result)
        return result

    def batch(self) -> Trajectory:
        """Full-batch Levenberg-Marquardt over every factor of the sequence (offline best answer)."""
        result = self._batch_values()
        return self._trajectory(_matrix(result.atPose2(X(k))) for k in self._ids)

    def gyro_bias(self, which: str = "smoothed") -> dict[int, float]:
        """Estimated gyro bias (rad/s) per frame with a bias state (``bias_model: state``)."""
        if which == "batch":
            result = self._batch_values()
            return {k: result.atDouble(B(k)) for k in sorted(set(self._final_bias) | set(self._bias_window))}
        out = dict(self._final_bias)
        out.update({k: self._fls.calculateEstimateDouble(B(k)) for k in self._bias_window})
        return out

    def wheel_scale(self, which: str = "smoothed") -> float | None:
        """Estimated wheel scale ``1 + s`` (wheel distance / true distance), None without a scale state."""
        if not self._has_scale:
            return None
        if which == "batch":
            return 1.0 + self._batch_values().atDouble(S(0))
        return 1.0 + self._fls.calculateEstimateDouble(S(0))

    def _marginal(self, k: int) -> np.ndarray:
        if self.cfg.smoother is SmootherKind.INCREMENTAL:
            return np.asarray(self._fls.marginalCovariance(X(k)))
        factors = gtsam.NonlinearFactorGraph()
        all_factors = self._fls.getFactors()
        for idx in range(all_factors.size()):
            f = all_factors.at(idx)
            if f is not None:
                factors.push_back(f)
        return np.asarray(gtsam.Marginals(factors, self._fls.calculateEstimate()).marginalCovariance(X(k)))

    def marginal_covariance(self, k: int, which: str = "smoothed") -> np.ndarray:
        """(3, 3) marginal covariance of X(k) in its local tangent (x, y, theta).

        Args:
            k: frame id.
            which: "smoothed" (current window, or when the frame left the window — needs
                ``record_covariance``), "online" (when the frame was added — needs
                ``record_covariance``) or "batch" (of the full-batch solution).
        Raises:
            GraphInputError: unknown frame, or a covariance that was not recorded.
        """
        k = int(k)
        if k not in self._seq:
            raise GraphInputError(f"frame {k} was never added")
        if which == "batch":
            if self._batch_marginals is None or self._batch_marginals[0] != len(self._ids):
                self._batch_marginals = (len(self._ids), gtsam.Marginals(self._all, self._batch_values()))
            return np.asarray(self._batch_marginals[1].marginalCovariance(X(k)))
        if which == "smoothed":
            if k in self._window:
                return self._marginal(k)
            if k in self._cov_final:
                return self._cov_final[k]
        elif which == "online":
            if k in self._cov_online:
                return self._cov_online[k]
        else:
            raise GraphInputError(f"which must be 'smoothed', 'online' or 'batch', got {which!r}")
        raise GraphInputError(f"no {which} covariance of frame {k}: set record_covariance: true to keep it")
