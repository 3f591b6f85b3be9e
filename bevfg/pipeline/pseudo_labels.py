"""Pseudo-labels for fine-tuning a learned front end on unlabelled footage (``bevfg adapt``).

Each source gives one :class:`network.labels.TrajectoryLabels` per sequence: per-frame SE(2)
body poses and a confidence weight per frame step. None of them reads the sequence's
ground-truth poses.

- ``speed``: the vehicle's own speed log (``Sequence.wheel``: v, and v_lat where an INS gives
  it) and yaw rate (the IMU's ``gyro_z`` when the sequence has an IMU log, else the wheel log's
  ``omega``), integrated over each frame interval by the graph's wheel integration
  (:func:`graph.measurements.integrate_wheel`: exact constant-curvature arcs per log sample).
  A step's weight is 0 where the log does not cover the interval (a gap longer than
  ``max_gap_s``, the log's end), ``standstill_weight`` while the vehicle stands (the step is
  shorter than ``standstill_m``), and falls as ``median_dt / dt`` for an interval longer than
  ``long_interval`` frame periods (a dropped frame: the dead reckoning drifts with time).
- ``geometric``: the training-free ``mono-ground`` front end (:mod:`bevfg.frontends.mono_ground`)
  run over consecutive frames and chained. A step's weight is ``min(1, (rel_sigma_ref / rel)^2)``
  with ``rel`` its translation sigma over its length (from the step's covariance), times
  ``predicted_weight`` when its scale was the Kalman prediction rather than the road's
  (``diagnostics["scale_source"]`` 2); a failed step (``ok`` false) has weight 0 and is chained
  with the previous step's motion so the poses stay continuous.
- ``auto``: ``speed`` when the sequence has a speed log with a yaw rate, else ``geometric``.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np

from bevfg.errors import BevfgError
from bevfg.geometry import se2_xyt
from bevfg.types import ImuLog, WheelLog
from network.labels import TrajectoryLabels

__all__ = [
    "LabelConfig",
    "LabelSource",
    "check_labels_possible",
    "geometric_labels",
    "resolve_source",
    "sequence_labels",
    "speed_labels",
    "step_table",
]


class LabelSource(enum.Enum):
    SPEED = "speed"
    GEOMETRIC = "geometric"
    AUTO = "auto"


@dataclass(frozen=True)
class LabelConfig:
    """How the pseudo-labels and their weights are made (module docstring)."""

    max_gap_s: float = 0.5  # speed: the longest gap between log samples inside a frame interval
    standstill_m: float = 0.05  # speed: a step shorter than this is a standstill
    standstill_weight: float = 0.1  # speed: the weight of a standstill step
    long_interval: float = 1.5  # speed: an interval over this many median frame periods loses weight
    rel_sigma_ref: float = 0.05  # geometric: relative translation sigma of a step of weight 1
    predicted_weight: float = 0.3  # geometric: factor for a step whose scale was predicted
    min_step_m: float = 0.1  # geometric: lengths below this count as this in the relative sigma


def _yaw_logs(wheel: WheelLog, imu: ImuLog | None) -> WheelLog:
    """The wheel log to integrate: speed only (yaw from the gyro) when there is a gyro, else as it is."""
    return dataclasses.replace(wheel, omega=None) if imu is not None else wheel


def speed_labels(
    stamps: np.ndarray, wheel: WheelLog, imu: ImuLog | None, cfg: LabelConfig = LabelConfig(), where: str = ""
) -> TrajectoryLabels:
    """Dead-reckoned poses (N, 3, 3) of frames at ``stamps`` (N,) from a speed log and a yaw rate.

    Args:
        stamps: frame times, s, on the logs' clock.
        wheel: the speed log (``v``, optional ``v_lat``, ``omega``).
        imu: the gyro log (its ``gyro_z`` is the yaw rate), or None (the wheel's ``omega``).
        where: names the sequence in errors.
    Raises:
        BevfgError: no yaw rate (a speed-only log without a gyro), or fewer than two frames.
    """
    from graph.config import ScaleModel, WheelNoiseConfig
    from graph.errors import SensorCoverageError
    from graph.measurements import integrate_wheel

    stamps = np.asarray(stamps, dtype=np.float64)
    if len(stamps) < 2:
        raise BevfgError(f"{where}: {len(stamps)} frame(s); speed labels need at least two")
    if imu is None and wheel.omega is None:
        raise BevfgError(
            f"{where}: the speed log has no yaw rate (no omega column) and the sequence no IMU log; "
            "speed labels need both speed and yaw rate (use --labels geometric)"
        )
    log = _yaw_logs(wheel, imu)
    wc = WheelNoiseConfig(scale_model=ScaleModel.ALLOWANCE, max_gap=cfg.max_gap_s)
    dt = np.diff(stamps)
    median_dt = float(np.median(dt)) if len(dt) else 0.0
    poses = np.empty((len(stamps), 3, 3))
    poses[0] = np.eye(3)
    weight = np.zeros(len(dt))
    last = np.eye(3)
    for k in range(len(dt)):
        try:
            inc = integrate_wheel(log, stamps[k], stamps[k + 1], wc, imu=imu)
        except SensorCoverageError:
            step = last  # not covered: continue at the last speed, never sampled (weight 0)
        else:
            step = last = inc.T_ij
            w = cfg.standstill_weight if inc.distance < cfg.standstill_m else 1.0
            if dt[k] > cfg.long_interval * median_dt:
                w *= median_dt / dt[k]
            weight[k] = w
        poses[k + 1] = poses[k] @ step
    return TrajectoryLabels(poses, weight, "speed")


def _step_weight(rel, cfg: LabelConfig) -> float:
    """Weight of one ok geometric step (its :class:`bevfg.types.RelativePose`)."""
    length = max(float(np.hypot(*rel.T_ij[:2, 2])), cfg.min_step_m)
    sigma = float(np.sqrt(max(np.trace(np.asarray(rel.cov)[:2, :2]), 0.0)))
    w = 1.0 if sigma <= 0 else min(1.0, (cfg.rel_sigma_ref * length / sigma) ** 2)
    if (rel.diagnostics or {}).get("scale_source") == 2.0:
        w *= cfg.predicted_weight
    return w


def geometric_labels(seq, cfg: LabelConfig = LabelConfig(), progress: bool = False) -> TrajectoryLabels:
    """Poses (N, 3, 3) of ``seq``'s frames chained from the mono-ground front end's consecutive steps.

    Raises BevfgError naming the sequence when the front end cannot run on its camera.
    """
    from bevfg.progress import progress_bar

    frontend = _geometric_frontend(seq)
    n = len(seq)
    poses = np.empty((n, 3, 3))
    poses[0] = np.eye(3)
    weight = np.zeros(n - 1)
    last = np.eye(3)
    prev = frontend.encode(seq.image(0), 0, float(seq.stamps[0]))
    bar = progress_bar(total=n - 1, disable=not progress, desc=f"geometric labels {seq.name}", unit="frame")
    for k in range(1, n):
        code = frontend.encode(seq.image(k), k, float(seq.stamps[k]))
        rel = frontend.match(prev, code)
        if rel.ok and np.isfinite(rel.T_ij).all():
            last = np.asarray(rel.T_ij, dtype=np.float64)
            weight[k - 1] = _step_weight(rel, cfg)
        poses[k] = poses[k - 1] @ last
        prev = code
        bar.update(1)
    bar.close()
    return TrajectoryLabels(poses, weight, "geometric")


def _geometric_frontend(seq):
    """The mono-ground front end for ``seq``'s camera, or a BevfgError saying why it cannot run."""
    from bevfg.frontends import make_frontend

    cam = seq.camera
    if cam is None or cam.K is None or not np.isfinite(np.asarray(cam.K, dtype=float)).all():
        raise BevfgError(f"{seq.root}: no camera intrinsics; geometric labels need them (and the camera mount)")
    height = float(np.asarray(cam.T_body_cam)[2, 3])
    if not height > 0:
        raise BevfgError(
            f"{seq.root}: the camera mount (T_body_cam) puts the camera {height:g} m above the ground; geometric "
            "labels take their scale from the road and need the camera's height over it"
        )
    return make_frontend("mono-ground", cam)


def check_labels_possible(seq, source: LabelSource) -> None:
    """Raise BevfgError, naming ``seq`` and what it lacks, when ``source`` cannot label it (before any work)."""
    if source is LabelSource.SPEED:
        if seq.wheel is None:
            raise BevfgError(
                f"{seq.root}: has no speed log (wheel odometry or INS velocities); --labels speed needs the "
                "vehicle's speed and yaw rate (use --labels geometric)"
            )
        if seq.wheel.omega is None and seq.imu is None:
            raise BevfgError(
                f"{seq.root}: its speed log has no yaw rate (omega) and it has no IMU log; --labels speed needs "
                "both (use --labels geometric)"
            )
    elif source is LabelSource.GEOMETRIC:
        _geometric_frontend(seq)


def resolve_source(seq, source: LabelSource) -> LabelSource:
    """``auto`` -> speed when ``seq`` has a speed log with a yaw rate (its own or a gyro's), else geometric."""
    if source is not LabelSource.AUTO:
        return source
    has_speed = seq.wheel is not None and (seq.wheel.omega is not None or seq.imu is not None)
    return LabelSource.SPEED if has_speed else LabelSource.GEOMETRIC


def sequence_labels(seq, source: LabelSource, cfg: LabelConfig = LabelConfig(), progress: bool = False):
    """The pseudo-labels of ``seq`` from ``source`` (``auto`` resolved), after :func:`check_labels_possible`."""
    source = resolve_source(seq, source)
    check_labels_possible(seq, source)
    if source is LabelSource.SPEED:
        return speed_labels(seq.stamps, seq.wheel, seq.imu, cfg, where=str(seq.root))
    return geometric_labels(seq, cfg, progress)


def step_table(labels: TrajectoryLabels) -> np.ndarray:
    """(N - 1, 4) per step: forward x, lateral y (m), yaw (rad) of ``T_k,k+1``, and its weight."""
    steps = np.linalg.inv(labels.poses[:-1]) @ labels.poses[1:]
    return np.column_stack([se2_xyt(steps), labels.step_weight])
