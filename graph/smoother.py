"""Sliding-window Pose2 smoother over X(k): visual edges, wheel and gyro factors, fixed-lag + batch.

The graph, built in the order of GTSAM's own examples (the factors of each sensor are
built in :mod:`graph.factors`, their noise models in :mod:`graph.noise`):

1. a prior on the first pose (``prior_sigma``);
2. for each new frame k, up to K visual ``BetweenFactorPose2(X(i), X(k), T_ik)`` to frames
   still in the window, each wrapped in a robust kernel (Huber/Cauchy) on its whitened
   residual;
3. optionally a wheel factor from the previous frame p (with the wheel scale state) and a
   gyro yaw constraint (with the gyro bias states);
4. a constant-velocity bridge with a large covariance when nothing else ties frame k to
   the window (a warning says so), so the system is never singular;
5. the new factors go to GTSAM's fixed-lag smoother (iSAM2 or batch LM over the window),
   which marginalises frames older than the window;
6. at the end, :meth:`SlidingWindowSmoother.batch` re-solves all factors of the sequence
   with Levenberg-Marquardt, starting from the fixed-lag estimates.

Where things are: the keys in :mod:`graph.keys`, the checks of each measurement in
:mod:`graph.checks`, the counters, warnings and edge records in :mod:`graph.records`, the
initial values' maths in :mod:`graph.initial`, and the fixed-lag window (what is in it,
what left it, the batch solve) in :mod:`graph.window`. This module joins them per frame
and keeps the raw chain and the online estimates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from bevfg.types import RelativePose, Trajectory
from graph import checks, factors, noise
from graph.config import BiasModel, GraphConfig
from graph.errors import GraphInputError
from graph.factors import FrameFactors, from_pose2, to_pose2
from graph.initial import consensus, velocity_step
from graph.keys import SCALE_KEY, bias_key, pose_key
from graph.measurements import GyroIncrement, WheelIncrement
from graph.records import EdgeRecord, Ledger, Rejection, SmootherStats
from graph.window import FixedLagWindow

__all__ = ["EdgeRecord", "SlidingWindowSmoother", "SmootherStats"]


class SlidingWindowSmoother:
    """Causal fixed-lag Pose2 smoother plus an offline batch solve over the same factors.

    Args:
        cfg: the graph settings.
        T_w0: (3, 3) SE(2) world pose of the first frame (identity by default).
        frame_label: how the gap and timestamp warnings name frame id k (default: k), e.g. the
            caller's frame number when its frame ids count something else.
        log_warnings: False keeps the warnings in :attr:`events` only (not the logger), e.g.
            for a second smoother over the same frames, whose warnings repeat the first's.

    Call :meth:`add_frame` once per frame in increasing frame id; read the outputs with
    :meth:`raw_chain`, :meth:`online`, :meth:`smoothed`, :meth:`batch` and
    :meth:`marginal_covariance`; :attr:`stats` counts rejected and bridged measurements
    and :attr:`events` holds the warnings issued.
    """

    def __init__(
        self,
        cfg: GraphConfig | None = None,
        T_w0: np.ndarray | None = None,
        *,
        frame_label: Callable[[int], int] | None = None,
        log_warnings: bool = True,
    ):
        self.cfg = cfg if cfg is not None else GraphConfig()
        self.T_w0 = np.eye(3) if T_w0 is None else np.asarray(T_w0, dtype=np.float64)
        if not checks.is_se2(self.T_w0):
            raise GraphInputError(f"T_w0 must be a (3, 3) SE(2) matrix, got\n{self.T_w0}")
        self._window = FixedLagWindow(self.cfg)
        self._ids, self._stamps = self._window.ids, self._window.stamps  # frame ids and stamps in order added
        self._raw: dict[int, np.ndarray] = {}
        self._online: dict[int, np.ndarray] = {}
        self._cov_online: dict[int, np.ndarray] = {}
        self._ledger = Ledger(log=log_warnings)
        self._label = frame_label or (lambda k: k)
        self.events: list[str] = self._ledger.events  # warnings issued
        self.edges: list[EdgeRecord] = self._ledger.edges  # one record per measurement
        self._pending_stamp = 0.0  # stamp of the frame being added
        self._prev_stamp_bad = False  # the previous frame's stamp was not after its predecessor's

    # ------------------------------------------------------------------ bookkeeping

    @property
    def stats(self) -> SmootherStats:
        """A snapshot of the counters."""
        return dataclasses.replace(self._ledger.stats)

    @property
    def frame_ids(self) -> np.ndarray:
        """(N,) frame ids added so far."""
        return np.asarray(self._ids, dtype=np.int64)

    def window_ids(self) -> list[int]:
        """Frame ids currently in the fixed-lag window (oldest first)."""
        return list(self._window.poses)

    def _check_stamp(self, k: int, t: float) -> bool:
        """Warn about a stamp not after the previous one and a gap in the frame ids.

        Returns whether the wheel/gyro interval into frame k can be trusted: a stamp not
        after its predecessor's makes the intervals on both sides of it meaningless
        (either stamp may be the wrong one).
        """
        kp, tp = self._ids[-1], self._stamps[-1]
        stamp_ok = t > tp and not self._prev_stamp_bad
        name = self._label
        if t <= tp:
            self._ledger.stats.bad_stamps += 1
            self._ledger.warn(
                f"frame {name(k)}: timestamp {t:.6f} s is not after frame {name(kp)}'s {tp:.6f} s; "
                "the wheel/gyro increments into this frame and the next are ignored"
            )
        self._prev_stamp_bad = t <= tp
        if k != kp + 1:
            self._ledger.stats.frame_gaps += 1
            gap = f"frame {name(kp + 1)} is" if k == kp + 2 else f"frames {name(kp + 1)}..{name(k - 1)} are"
            self._ledger.warn(f"frame {name(k)}: {gap} missing (gap in frame ids)")
        return stamp_ok

    def _window_rejection(self, i: int, j: int, k: int, n: int) -> Rejection | None:
        """Visual edge (i, j) must end at the new frame k (clock n) and start in the window."""
        if j != k or i >= j:
            reason = f"edge ({i}, {j}) does not end at the new frame {k} from an earlier frame"
            return Rejection("rejected_index", reason)
        if i not in self._window.seq:
            return Rejection("rejected_index", f"edge ({i}, {j}) starts at frame {i}, which was never added")
        if not self._window.holds(i, n):
            reason = f"edge ({i}, {j}) starts at frame {i}, outside the {self.cfg.window}-frame window"
            return Rejection("rejected_outside_window", reason)
        return None

    # ------------------------------------------------------------------ initial values

    def _velocity_step(self, poses: dict[int, np.ndarray], k: int) -> np.ndarray:
        """Constant-velocity guess of T_{p k} from the last two frames of ``poses`` (identity before)."""
        if len(self._ids) < 2:
            return np.eye(3)
        kpp, kp = self._ids[-2], self._ids[-1]
        tpp, tp, t = self._stamps[-2], self._stamps[-1], self._pending_stamp
        ratio = (t - tp) / (tp - tpp) if tp > tpp and t > tp else (k - kp) / (kp - kpp)
        return velocity_step(poses[kpp], poses[kp], ratio)

    def _current_velocity_step(self, k: int) -> np.ndarray:
        """:meth:`_velocity_step` from the latest estimates of the last two frames."""
        return self._velocity_step({f: self._window.current(f) for f in self._ids[-2:]}, k)

    def _consensus_guess(self, k: int, edges: list[RelativePose], wheel: WheelIncrement | None) -> np.ndarray:
        """Initial X(k): the visual prediction that most other predictions agree with.

        Each edge (i, k) predicts ``X(i) @ T_ik``; the wheel increment and a
        constant-velocity step vote too (:func:`consensus`); so a gross outlier does not
        become the linearisation point, from which a redescending kernel (Cauchy) could
        not recover.
        """
        preds = [self._window.estimate(e.i) @ np.asarray(e.T_ij, dtype=np.float64) for e in edges]
        if len(preds) == 1 and wheel is None:
            return preds[0]
        info = [np.linalg.inv(noise.visual_covariance(e, self.cfg.visual)) for e in edges]
        voters = list(zip(preds, info, strict=True))
        kp = self._ids[-1]
        if wheel is not None:
            cov = noise.wheel_covariance(wheel, self.cfg.wheel)
            voters.append((self._window.estimate(kp) @ np.asarray(wheel.T_ij, dtype=np.float64), np.linalg.inv(cov)))
        if len(self._ids) >= 2:
            T_cv = self._window.current(kp) @ self._current_velocity_step(k)
            voters.append((T_cv, np.diag(1.0 / np.square(self.cfg.bridge_sigma))))
        return consensus(preds, voters)

    # ------------------------------------------------------------------ main entry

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
            (3, 3) SE(2) online ``T_wk`` (:meth:`online`), from the measurements up to frame k.
        Raises:
            GraphInputError: ``k`` not larger than the previous id, or ``t`` not finite.
        """
        k = int(k)
        t = float(t)
        if self._ids and k <= self._ids[-1]:
            raise GraphInputError(f"frame ids must increase: got {k} after {self._ids[-1]}")
        if not np.isfinite(t):
            raise GraphInputError(f"frame {k}: timestamp {t} is not finite")
        n = len(self._ids)  # the smoother clock of this frame
        new = FrameFactors(stamps={pose_key(k): float(n)})
        self._pending_stamp = t
        if n == 0:
            init = self._add_first(new, k, visual, wheel, gyro)
        else:
            init = self._add_linked(new, k, n, visual, wheel, gyro)
        new.values.insert(pose_key(k), to_pose2(init))
        self._window.update(new, k, t)
        self._ledger.stats.frames += 1
        self._online[k] = self._window.online_pose(k, self._online[self._ids[-2]] if n else None)
        if self.cfg.record_covariance:
            self._cov_online[k] = self._window.marginal(k)
        return self._online[k]

    def _add_first(
        self,
        new: FrameFactors,
        k: int,
        visual: Sequence[RelativePose],
        wheel: WheelIncrement | None,
        gyro: GyroIncrement | None,
    ) -> np.ndarray:
        """The first frame: the prior, nothing else. Returns its initial pose T_w0."""
        factors.add_prior(new, k, self.T_w0, self.cfg.prior_sigma)
        self._ledger.record(k, k, "prior")
        for e in visual:
            self._ledger.count(e.i, e.j, "visual", Rejection("rejected_index", "the first frame cannot have edges"))
        if wheel is not None or gyro is not None:
            self._ledger.record(k, k, "wheel/gyro", "the first frame has no previous frame")
        self._raw[k] = self.T_w0.copy()
        return self.T_w0

    def _add_linked(
        self,
        new: FrameFactors,
        k: int,
        n: int,
        visual: Sequence[RelativePose],
        wheel: WheelIncrement | None,
        gyro: GyroIncrement | None,
    ) -> np.ndarray:
        """Factors tying frame k (clock n) to the window. Returns its initial pose."""
        kp = self._ids[-1]
        stamp_ok = self._check_stamp(k, self._pending_stamp)
        self._window.marginalise(n)
        edges = checks.screen_visual(k, visual, lambda i, j: self._window_rejection(i, j, k, n), self.cfg, self._ledger)
        sensors = self.cfg.sensors
        if wheel is not None and not (sensors.wheel or (not edges and sensors.wheel_bridges_gaps)):
            # switched off and not bridging a gap: neither screened, nor a factor, nor a first guess
            self._ledger.count(kp, k, "wheel", Rejection("ignored_by_config", "wheel switched off (sensors.wheel)"))
            wheel = None
        wheel = checks.screen_wheel(k, kp, wheel, self.cfg.wheel, stamp_ok, self._ledger)
        gyro = checks.screen_gyro(k, kp, gyro, self.cfg, stamp_ok, self._ledger)
        for e in edges:
            factors.add_visual(new, k, e, self.cfg.visual)
            self._ledger.record(e.i, k, "visual")
            self._ledger.stats.visual_edges += 1
        init = self._consensus_guess(k, edges, wheel) if edges else None
        use_wheel = wheel is not None
        if use_wheel:
            self._add_wheel(new, k, kp, wheel, bridging=not edges)
            if init is None:
                init = self._window.estimate(kp) @ np.asarray(wheel.T_ij, dtype=np.float64)
        if not edges and not use_wheel:
            init = self._add_bridge(new, k, kp)
        elif not edges and not wheel.yaw_known and gyro is None:  # a speed-only wheel leaves the yaw free
            self._add_bridge(new, k, kp)
        if gyro is not None:
            self._add_gyro(new, k, kp, n, gyro)
        self._raw[k] = self._raw_step(k, kp, edges, wheel)
        return init

    def _add_wheel(self, new: FrameFactors, k: int, kp: int, wheel: WheelIncrement, bridging: bool) -> None:
        self._window.has_scale = factors.add_wheel(new, kp, k, wheel, self.cfg.wheel, self._window.has_scale)
        self._ledger.record(kp, k, "wheel")
        self._ledger.stats.wheel_factors += 1
        if bridging and self.cfg.sensors.visual:
            self._ledger.stats.wheel_bridged += 1
            self._ledger.warn(f"frame {k}: no usable visual edge; tied to frame {kp} by wheel odometry only")

    def _add_bridge(self, new: FrameFactors, k: int, kp: int) -> np.ndarray:
        """Constant-velocity bridge from frame kp; returns the initial X(k) it predicts."""
        T_pk = self._current_velocity_step(k)
        sig = noise.bridge_sigmas(self.cfg.bridge_sigma, k - kp)
        factors.add_bridge(new, kp, k, T_pk, sig)
        self._ledger.record(kp, k, "bridge", "")
        self._ledger.stats.velocity_bridged += 1
        self._ledger.warn(
            f"frame {k}: no usable visual edge and no wheel increment; bridged from frame {kp} "
            f"with a constant-velocity guess (sigmas {', '.join(f'{x:.3g}' for x in sig)})"
        )
        return self._window.estimate(kp) @ T_pk

    def _add_gyro(self, new: FrameFactors, k: int, kp: int, n: int, gyro: GyroIncrement) -> None:
        gc = self.cfg.gyro
        dt = gyro.t1 - gyro.t0 if gyro.t1 > gyro.t0 else self._pending_stamp - self._stamps[-1]
        link = None
        if gc.bias_model is BiasModel.STATE:
            link = self._window.bias_link(n, self._pending_stamp)
            if link is None and self._window.final_bias:
                self._ledger.warn(f"frame {k}: gyro bias chain restarted (no bias state left in the window)")
            self._window.biases.append(k)
        factors.add_gyro(new, kp, k, gyro, dt, gc, link, float(n))
        self._ledger.record(kp, k, "gyro")
        self._ledger.stats.gyro_factors += 1

    def _raw_step(self, k: int, kp: int, edges: list[RelativePose], wheel: WheelIncrement | None) -> np.ndarray:
        """Raw chain: the consecutive visual edge (the paper baseline), else a fallback."""
        for e in edges:
            if e.i == kp:
                return self._raw[kp] @ np.asarray(e.T_ij, dtype=np.float64)
        self._ledger.stats.raw_fallbacks += 1
        if edges:  # the most recent skip edge
            e = edges[0]
            return self._raw[e.i] @ np.asarray(e.T_ij, dtype=np.float64)
        if wheel is not None:
            return self._raw[kp] @ np.asarray(wheel.T_ij, dtype=np.float64)
        return self._raw[kp] @ self._velocity_step(self._raw, k)

    # ------------------------------------------------------------------ outputs

    def raw_chain(self) -> Trajectory:
        """Consecutive visual edges chained, no smoothing (the paper baseline).

        A frame without its consecutive edge uses the most recent skip edge, else the
        wheel increment, else a constant-velocity step (counted in ``stats.raw_fallbacks``).
        """
        return self._window.trajectory(self._raw[k] for k in self._ids)

    def online(self) -> Trajectory:
        """Causal output: each frame's estimate when it was added (``outputs: estimate``), or
        chained from the solve that added it (``chained``, :meth:`FixedLagWindow.online_pose`)."""
        return self._window.trajectory(self._online[k] for k in self._ids)

    def smoothed(self) -> Trajectory:
        """Fixed-lag output: each frame's estimate when it left the window, the window's at the end
        (``outputs: chained``: chained as :meth:`online`'s, :meth:`FixedLagWindow.smoothed_poses`)."""
        return self._window.trajectory(self._window.smoothed_poses())

    def batch(self) -> Trajectory:
        """Full-batch Levenberg-Marquardt over every factor of the sequence (offline best answer)."""
        result = self._window.batch_values()
        return self._window.trajectory(from_pose2(result.atPose2(pose_key(k))) for k in self._ids)

    def gyro_bias(self, which: str = "smoothed") -> dict[int, float]:
        """Estimated gyro bias (rad/s) per frame with a bias state (``bias_model: state``)."""
        if which == "batch":
            result = self._window.batch_values()
            frames = sorted(set(self._window.final_bias) | set(self._window.biases))
            return {k: result.atDouble(bias_key(k)) for k in frames}
        return self._window.smoothed_bias()

    def wheel_scale(self, which: str = "smoothed") -> float | None:
        """Estimated wheel scale ``1 + s`` (wheel distance / true distance), None without a scale state."""
        if not self._window.has_scale:
            return None
        if which == "batch":
            return 1.0 + self._window.batch_values().atDouble(SCALE_KEY)
        return 1.0 + self._window.scale()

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
        if k not in self._window.seq:
            raise GraphInputError(f"frame {k} was never added")
        if which == "batch":
            return self._window.batch_marginal(k)
        if which == "smoothed":
            if k in self._window.poses:
                return self._window.marginal(k)
            if k in self._window.cov_final:
                return self._window.cov_final[k]
        elif which == "online":
            if k in self._cov_online:
                return self._cov_online[k]
        else:
            raise GraphInputError(f"which must be 'smoothed', 'online' or 'batch', got {which!r}")
        raise GraphInputError(f"no {which} covariance of frame {k}: set record_covariance: true to keep it")
