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
from bevfg.geometry import se2_inverse
from bevfg.types import ImuLog, RelativePose, Trajectory, WheelLog


@dataclass
class OdometryLog:
    """What happened during a run: every edge, and every frame that was skipped."""

    edges: list[RelativePose] = field(default_factory=list)
    skipped: list[tuple[int, str]] = field(default_factory=list)  # (frame index, reason)
    sensor_notes: list[str] = field(default_factory=list)
    beyond_baseline: int = 0  # skip edges not matched: predicted motion beyond the front end's max_baseline_m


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
    """

    def __init__(
        self,
        frontend: FrontEnd,
        graph_cfg,
        wheel: WheelLog | None = None,
        imu: ImuLog | None = None,
        visual_baseline: bool = True,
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
        code = self.frontend.encode(image, k, float(t), attitude=attitude)
        visual = []
        predicted = None  # the new frame's pose predicted from the consecutive edge
        for n, (prev_key, prev) in enumerate(reversed(self.window)):  # most recent first: consecutive edge leads
            T_pred = self._predicted_motion(prev_key, predicted) if n > 0 else None
            if T_pred is not None and self.max_baseline_m and np.hypot(*T_pred[:2, 2]) > self.max_baseline_m:
                self.log.beyond_baseline += 1
                continue
            rel = self.frontend.match(prev, code, prior=T_pred if self.frontend.takes_prior else None)
            self.log.edges.append(rel)
            visual.append(replace(rel, i=prev_key, j=key))  # the graph counts in keys, not frame indices
            if n == 0 and rel.ok and self._tracks_online and prev_key in self._online:
                predicted = self._online[prev_key] @ np.asarray(rel.T_ij, dtype=np.float64)
        wheel = gyro = None
        if self.window:
            wheel, gyro = self._increments(self.window[-1][1].t, float(t))
        pose = self.smoother.add_frame(key, float(t), visual=visual, wheel=wheel, gyro=gyro)
        if self.visual_only is not None:
            bridge = wheel if self.cfg.sensors.wheel_bridges_gaps else None
            self.visual_only.add_frame(key, float(t), visual=visual, wheel=bridge if not visual else None)
        self.window.append((key, code))
        if self._tracks_online:
            self._online[key] = np.asarray(pose, dtype=np.float64)
            for old in [q for q in self._online if q < key - self.cfg.max_visual_edges]:
                del self._online[old]
        return pose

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
