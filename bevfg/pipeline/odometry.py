"""The odometry loop: encode each frame once, match it with up to K previous frames,
feed the graph. Usable frame by frame (``Odometry.step``) from a robot loop, and by
``bevfg run`` / ``bevfg batch`` over whole sequences.
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.geometry import se2_inverse, se2_xyt
from bevfg.pipeline.guard import ForwardMonitor, forward, skip_edge_verdict
from bevfg.types import ImuLog, RelativePose, Trajectory, WheelLog

#: With a monitor against a geometric front end, every this many frames are checked.
CHECK_EVERY = 10


@dataclass
class OdometryLog:
    """What happened during a run: every edge, and every frame that was skipped."""

    edges: list[RelativePose] = field(default_factory=list)
    skipped: list[tuple[int, str]] = field(default_factory=list)  # (frame index, reason)
    sensor_notes: list[str] = field(default_factory=list)
    beyond_baseline: int = 0  # skip edges not matched: predicted motion beyond the front end's max_baseline_m
    skip_inflated: int = 0  # learned skip edges whose covariance was inflated to cover their chain
    skip_rejected: int = 0  # learned skip edges rejected: forward motion beyond ratio_max of their chain's
    switched: dict | None = None  # {"frame", "to", "reason"} when the monitor switched to the fallback front end
    monitor: dict | None = None  # the running learned-vs-reference check's state at the end


class Odometry:
    """Streaming visual(-wheel-gyro) odometry.

    Args:
        frontend: any :class:`bevfg.frontends.FrontEnd`.
        graph_cfg: a :class:`graph.config.GraphConfig`; ``max_visual_edges`` is K.
        wheel, imu: optional logs on the camera clock; used when the graph config's
            ``sensors.wheel`` / ``sensors.gyro`` ask for them (or to bridge visual gaps).
        visual_baseline: when wheel or gyro are fused, also run a visual-only graph on the
            same edges, so raw, visual-smoothed and fused results can be compared.

    ``step(image, t)`` returns the online (causal) pose of the new frame as a (3, 3) SE(2)
    matrix in the world frame of the first frame; ``trajectories()`` gives raw, online,
    smoothed and batch trajectories at the end (plus ``visual_smoothed`` and
    ``visual_batch`` with the visual baseline).

    A front end's ``max_baseline_m`` (a learned one: the largest motion it was trained on;
    None = no limit) bounds the skip edges: an older frame is matched only when the motion from it to the new
    frame, predicted from the online poses and the new consecutive edge, is within that
    distance: a learned matcher asked for a motion beyond its training range (and its
    search window) returns confident nonsense. Frames not matched for this reason are
    counted in ``log.beyond_baseline``.

    A front end with ``takes_prior`` (``bev-dwpvo-ground``) gets, for each skip edge, the motion
    predicted the same way as ``match(..., prior=T_ij)`` (every other call has ``prior=None``): its
    ground tracker then starts from the chained consecutive steps rather than from the network's
    own skip-edge guess, which is poor for long edges.

    The skip edges of a front end with covariances are checked against the chain of consecutive
    edges they span (:func:`~bevfg.pipeline.guard.skip_edge_verdict`): a forward motion beyond
    2x either way or a heading change more than 5° from the chain's is rejected, a covariance
    inflated to cover a forward or heading difference beyond 3 sigma (``log.skip_rejected``,
    ``log.skip_inflated``; ``edges.csv`` columns ``guard``: 0 kept, 1 inflated, 2 rejected,
    ``chain_ratio``, ``chain_z``, ``chain_dyaw``). A learned front end (``takes_model``) is
    never trusted as is either:

    - the motion compared with ``max_baseline_m`` comes from the wheel log when there is one
      (its distance over the interval), else the predicted motion divided by the monitor's
      measured learned / reference ratio, so a model that shrinks motion cannot hide long edges;
    - with ``monitor`` (a :class:`~bevfg.pipeline.guard.ForwardMonitor`; ``bevfg run --frontend
      auto``), its consecutive edges are compared with the wheel's distance (every frame, when
      the monitor's reference is "wheel") or with ``fallback``'s edges (every ``CHECK_EVERY``-th
      frame); when the monitor reports a disagreement the run switches to ``fallback`` for good
      (``log.switched``): that frame's consecutive edge is ``fallback``'s, older frames are
      dropped from the window.
    """

    def __init__(
        self,
        frontend: FrontEnd,
        graph_cfg,
        wheel: WheelLog | None = None,
        imu: ImuLog | None = None,
        visual_baseline: bool = True,
        monitor: ForwardMonitor | None = None,
        fallback: FrontEnd | None = None,
    ):
        from graph.smoother import SlidingWindowSmoother

        self.frontend = frontend
        self.cfg = graph_cfg
        self._frame_of_key: dict[int, int] = {}  # graph key -> frame index, skipped frames included
        label = self._frame_label
        self.smoother = SlidingWindowSmoother(graph_cfg, frame_label=label)  # its warnings name frames
        self.fusing = (wheel is not None and graph_cfg.sensors.wheel) or (imu is not None and graph_cfg.sensors.gyro)
        self.visual_only = None
        if self.fusing and visual_baseline:
            sensors = replace(graph_cfg.sensors, wheel=False, gyro=False)
            # Same frames, same gaps: its warnings would repeat the main smoother's (kept in .events).
            self.visual_only = SlidingWindowSmoother(
                replace(graph_cfg, sensors=sensors), frame_label=label, log_warnings=False
            )
        self.window: deque[tuple[int, FrameCode]] = deque(maxlen=graph_cfg.max_visual_edges)
        self.wheel = wheel
        self.imu = imu
        self.log = OdometryLog()
        self._next_k = 0  # frame index of the next frame when step() is called without one
        self._key = 0  # graph key of the next slot: consecutive over processed (and skipped) frames
        self._online: dict[int, np.ndarray] = {}  # key -> online pose, for the baseline check
        self.max_baseline_m = frontend.max_baseline_m
        self._tracks_online = bool(self.max_baseline_m or frontend.takes_prior)  # keep online poses to predict from
        self._use_wheel = wheel is not None and (graph_cfg.sensors.wheel or graph_cfg.sensors.wheel_bridges_gaps)
        self._use_gyro = imu is not None and graph_cfg.sensors.gyro
        self.monitor = monitor
        self.fallback = fallback
        self._guard_skips = bool(frontend.has_covariance)
        self._learned = bool(frontend.takes_model)
        self._steps: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}  # key -> its consecutive edge (T, cov)
        self._prev: tuple | None = None  # (image, k, t) of the last frame, for the monitor's geometric checks
        self._n = 0  # frames processed

    def _increments(self, t0: float, t1: float):
        from graph.measurements import integrate_gyro, integrate_wheel

        wheel = gyro = None
        if self._use_wheel:
            try:
                wheel = integrate_wheel(self.wheel, t0, t1, self.cfg, self.imu)
            except BevfgError as e:
                self.log.sensor_notes.append(f"wheel [{t0:.3f}, {t1:.3f}]: {e}")
        if self._use_gyro:
            try:
                gyro = integrate_gyro(self.imu, t0, t1, self.cfg)
            except BevfgError as e:
                self.log.sensor_notes.append(f"gyro [{t0:.3f}, {t1:.3f}]: {e}")
        return wheel, gyro

    def step(self, image: np.ndarray, t: float, k: int | None = None, attitude: np.ndarray | None = None) -> np.ndarray:
        """Process one frame: (H, W, 3) uint8 RGB image at time t -> online pose (3, 3).

        ``attitude``: the body's (pitch, roll) in radians at t, for a front end that lifts each
        frame at it (``frontend.needs_attitude``); passed on to its ``encode``.
        """
        k = self._next_k if k is None else int(k)
        self._next_k = k + 1
        key = self._key
        self._key += 1
        self._frame_of_key[key] = k
        if self.log.switched and not self.frontend.needs_attitude:
            attitude = None  # the caller's attitudes were for the front end switched from
        code = self.frontend.encode(image, k, float(t), attitude=attitude)
        wheel = gyro = None
        if self.window:
            wheel, gyro = self._increments(self.window[-1][1].t, float(t))
        visual = self._visual_edges(key, code, float(t))
        if self.monitor is not None and self.window:
            switched = self._monitor_step(key, k, image, float(t), visual, wheel)
            if switched is not None:
                visual, code = switched
        pose = self.smoother.add_frame(key, float(t), visual=visual, wheel=wheel, gyro=gyro)
        if self.visual_only is not None:
            bridge = wheel if self.cfg.sensors.wheel_bridges_gaps else None
            self.visual_only.add_frame(key, float(t), visual=visual, wheel=bridge if not visual else None)
        self.window.append((key, code))
        self._prev = (image, k, float(t)) if self.monitor is not None else None
        self._n += 1
        if self._tracks_online:
            self._online[key] = np.asarray(pose, dtype=np.float64)
        for old in [q for q in self._online if q < key - self.cfg.max_visual_edges]:
            del self._online[old]
        for old in [q for q in self._steps if q <= key - self.cfg.max_visual_edges]:
            del self._steps[old]
        return pose

    def _visual_edges(self, key: int, code: FrameCode, t: float) -> list[RelativePose]:
        """Match the new frame with the window (most recent first); the graph's edges, in keys."""
        visual = []
        predicted = None  # the new frame's pose predicted from the consecutive edge
        for n, (prev_key, prev) in enumerate(reversed(self.window)):  # most recent first: consecutive edge leads
            T_pred = self._predicted_motion(prev_key, predicted) if n > 0 else None
            beyond = T_pred is not None and self.max_baseline_m
            if beyond and self._baseline(prev.t, t, T_pred) > self.max_baseline_m:
                self.log.beyond_baseline += 1
                continue
            rel = self.frontend.match(prev, code, prior=T_pred if self.frontend.takes_prior else None)
            if n == 0 and rel.ok:
                self._steps[key] = (np.asarray(rel.T_ij, dtype=np.float64), rel.cov)
            elif n > 0 and self._guard_skips:
                rel = self._guarded(prev_key, key, rel)
            self.log.edges.append(rel)
            if rel.diagnostics.get("guard") == 2:
                continue
            visual.append(replace(rel, i=prev_key, j=key))  # the graph counts in keys, not frame indices
            if n == 0 and rel.ok and self._tracks_online and prev_key in self._online:
                predicted = self._online[prev_key] @ np.asarray(rel.T_ij, dtype=np.float64)
        return visual

    def _chain(self, i_key: int, j_key: int) -> tuple[np.ndarray, float, float] | None:
        """The consecutive edges from key ``i_key`` to ``j_key`` composed, and their summed forward
        and heading variances (None when one is missing or has no covariance)."""
        T, var, var_yaw = np.eye(3), 0.0, 0.0
        for q in range(i_key + 1, j_key + 1):
            if q not in self._steps or self._steps[q][1] is None:
                return None
            Tq, cov = self._steps[q]
            T = T @ Tq
            var += forward(Tq, cov)[1]
            var_yaw += float(np.asarray(cov)[2, 2])
        return T, var, var_yaw

    def _guarded(self, i_key: int, j_key: int, rel: RelativePose) -> RelativePose:
        """A skip edge checked against its chain: kept, inflated or rejected (``diagnostics["guard"]``)."""
        chain = self._chain(i_key, j_key)
        if chain is None or not rel.ok or rel.cov is None:
            return rel
        T_chain, var, var_yaw = chain
        yaw = ((float(se2_xyt(rel.T_ij)[2]), float(np.asarray(rel.cov)[2, 2])), (float(se2_xyt(T_chain)[2]), var_yaw))
        v = skip_edge_verdict(forward(rel.T_ij, rel.cov), (float(np.hypot(*T_chain[:2, 2])), var), yaw=yaw)
        diag = {**rel.diagnostics, "chain_ratio": v.ratio, "chain_z": v.z, "chain_dyaw": v.yaw_diff}
        if v.rejected:
            self.log.skip_rejected += 1
            return replace(rel, diagnostics={**diag, "guard": 2})
        if v.scale > 1.0:
            self.log.skip_inflated += 1
            cov = np.asarray(rel.cov, dtype=np.float64) * v.scale
            return replace(rel, cov=cov, diagnostics={**diag, "guard": 1})
        return replace(rel, diagnostics={**diag, "guard": 0})

    def _baseline(self, t_prev: float, t: float, T_pred: np.ndarray) -> float:
        """The motion from the frame at ``t_prev`` to the new one compared with ``max_baseline_m``, metres.

        For a learned front end: the wheel's distance when there is a log covering the interval,
        else the online prediction's divided by the monitor's learned / reference ratio when it
        has one. Otherwise (and for other front ends) the online prediction's.
        """
        from graph.measurements import integrate_wheel

        d = float(np.hypot(*T_pred[:2, 2]))
        if not self._learned:
            return d
        if self.wheel is not None:
            try:
                return float(integrate_wheel(self.wheel, t_prev, t, self.cfg).distance)
            except BevfgError:
                pass
        ratio = None if self.monitor is None else self.monitor.ratio()
        return d / ratio if ratio else d

    def _monitor_step(self, key, k, image, t, visual, wheel):
        """Feed the monitor this frame's consecutive edge; on a disagreement switch to the fallback.

        Returns None, or after a switch the frame's new ``(visual edges, code)``.
        """
        prev_key = self.window[-1][0]
        consec = next((e for e in visual if e.i == prev_key), None)
        geo = None
        if self.monitor.reference == "wheel":
            if consec is not None and wheel is not None:
                ref = (wheel.distance, float(wheel.cov[0, 0]))
                self.monitor.add(forward(consec.T_ij, consec.cov), ref, (self._frame_label(prev_key), k))
        elif self.fallback is not None and self._prev is not None and self._n % CHECK_EVERY == 0:
            geo = self._fallback_step(k, image, t)
            if consec is not None and geo[0].ok:
                ref = forward(geo[0].T_ij, geo[0].cov)
                self.monitor.add(forward(consec.T_ij, consec.cov), ref, (self._frame_label(prev_key), k))
        verdict = self.monitor.verdict()
        if verdict is None or self.fallback is None or self._prev is None:
            return None
        rel, code = geo if geo is not None else self._fallback_step(k, image, t)
        self.log.switched = {"frame": int(k), "to": self.fallback.name, "reason": verdict}
        warnings.warn(f"frame {k}: switching to {self.fallback.name}: {verdict}", stacklevel=3)
        self.log.monitor = self.monitor_state()
        self.frontend, self.monitor = self.fallback, None
        self._guard_skips, self._learned = bool(self.frontend.has_covariance), bool(self.frontend.takes_model)
        self.max_baseline_m = self.frontend.max_baseline_m
        self._tracks_online = bool(self.max_baseline_m or self.frontend.takes_prior)
        self.window.clear()
        self.log.edges.append(rel)
        return ([replace(rel, i=prev_key, j=key)] if rel.ok else []), code

    def _fallback_step(self, k, image, t) -> tuple[RelativePose, FrameCode]:
        """The fallback front end's consecutive edge from the last frame to this one, and this frame's code."""
        image0, k0, t0 = self._prev
        c0 = self.fallback.encode(image0, k0, t0)
        c1 = self.fallback.encode(image, k, t)
        return self.fallback.match(c0, c1), c1

    def monitor_state(self) -> dict | None:
        """The monitor's reference, edges tested and current learned / reference ratio (None: no monitor)."""
        if self.monitor is None:
            return self.log.monitor
        return {"reference": self.monitor.reference, "tested": self.monitor.tested, "ratio": self.monitor.ratio()}

    def _predicted_motion(self, prev_key: int, predicted: np.ndarray | None) -> np.ndarray | None:
        """T_ij (3, 3) from frame ``prev_key`` to the new frame, predicted from the online poses and
        the new consecutive edge (None when either is missing)."""
        if predicted is None or prev_key not in self._online:
            return None
        return se2_inverse(self._online[prev_key]) @ predicted

    def _frame_label(self, key: int) -> int:
        """The frame index of graph key ``key`` (the key itself when unknown)."""
        return self._frame_of_key.get(key, key)

    def skip(self, k: int, reason: str) -> None:
        """Record that frame k could not be used (e.g. a corrupt image); the next frame links past it."""
        self.log.skipped.append((int(k), reason))
        self._next_k = int(k) + 1
        self._frame_of_key[self._key] = int(k)  # the graph's gap warning names this frame
        self._key += 1  # leave a gap: the graph bridges it and says so
        warnings.warn(f"frame {k} skipped: {reason}", stacklevel=2)

    def trajectories(self) -> dict[str, Trajectory]:
        """raw (chained consecutive edges), online, smoothed (fixed-lag) and batch trajectories."""
        out = {
            "raw": self.smoother.raw_chain(),
            "online": self.smoother.online(),
            "smoothed": self.smoother.smoothed(),
            "batch": self.smoother.batch(),
        }
        if self.visual_only is not None:
            out["visual_smoothed"] = self.visual_only.smoothed()
            out["visual_batch"] = self.visual_only.batch()
        to_frame = np.vectorize(self._frame_of_key.__getitem__, otypes=[np.int64])
        return {n: Trajectory(tr.stamps, tr.poses, to_frame(tr.frame_ids)) for n, tr in out.items()}

    @property
    def last_codes(self) -> tuple[FrameCode, ...]:
        """The front-end codes of the window, oldest first."""
        return tuple(code for _, code in self.window)
