"""``bevfg run`` as a function: one recorded sequence in, trajectories, metrics and plots out.

Outputs (one directory, ARCHITECTURE.md):
``raw.txt online.txt smoothed.txt batch.txt`` (KITTI format, SE(2) body poses lifted to
z = 0), the same as ``.tum`` with timestamps, ``gt.txt``/``gt.tum`` when the sequence has
ground truth, ``visual_smoothed.*``/``visual_batch.*`` (the graph without wheel/gyro)
when sensors are fused, ``edges.csv`` (every relative pose with covariance and
diagnostics), ``metrics.json`` and ``metrics.txt`` (the table), ``plots/*.png``,
``config.yaml`` (resolved options, graph config and model) and ``report.md``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bevfg.config import save_config, to_dict
from bevfg.errors import BevfgError, InputFileError
from bevfg.geometry import se2_relative, se2_xyt
from bevfg.io import atomic_write_text, write_kitti_poses, write_tum
from bevfg.types import Trajectory

#: The models shipped in the repository, used when no --model is given (per learned front end).
REPO = Path(__file__).resolve().parents[2]
DEFAULT_MODEL = REPO / "models" / "bevdwpvo-cpu"
#: The shipped levelled bev-dwpvo model (each frame lifted at the gyro's pitch and roll): the
#: default when the run has a three-axis gyro log, and bev-dwpvo-ground's (it refines its steps).
LEVELLED_MODEL = REPO / "models" / "bevdwpvo-cpu-level"
DEFAULT_MODELS = {
    "bev-dwpvo": DEFAULT_MODEL,
    "bev-regress": REPO / "models" / "bevregress-cpu",
    "bev-dwpvo-ground": LEVELLED_MODEL,
}


@dataclass(frozen=True)
class RunOptions:
    """Options of one run (CLI flags of ``bevfg run``; YAML entries of ``bevfg batch``)."""

    # front end name (bevfg.frontends.FRONTENDS), or "auto" (resolve_frontend): bev-dwpvo-ground
    # where the run has a three-axis gyro log and no --model, else bev-dwpvo
    frontend: str = "auto"
    model: str = ""  # model directory or checkpoint for learned front ends ("" = shipped model)
    backend: str = "onnx"  # onnx | torch (learned front ends)
    graph: str = "default"  # graph config name (configs/graph/) or YAML path
    graph_overrides: tuple[str, ...] = ()  # key=value overrides of the graph config
    wheel: str = ""  # wheel.csv to fuse ("auto": the sequence's own log; "" = none)
    imu: str = ""  # imu.csv to fuse ("auto": the sequence's own log; "" = none)
    stride: int = 0  # use every Nth frame (0: the model's recommended stride, 1 when it has none)
    start: int = 0  # first frame index (inclusive)
    end: int | None = None  # last frame index (exclusive); None = to the end
    lengths: tuple[float, ...] = ()  # RTE segment lengths, metres ("" = automatic)
    plots: bool = True  # write plots/*.png
    match_plots: int = 3  # BEV keypoint-match figures for this many frames


@dataclass
class RunResult:
    out: Path
    trajectories: dict[str, Trajectory]
    metrics: dict = field(default_factory=dict)
    table: str = ""
    frames_per_s: float = 0.0
    skipped: list = field(default_factory=list)


def _load_log(spec: str, own, reader, what: str):
    if not spec:
        return None
    if spec == "auto":
        if own is None:
            raise BevfgError(f"--{what} auto: the sequence has no {what} log")
        return own
    return reader(spec)


def resolve_frontend(opts: RunOptions, imu=None) -> str:
    """The front end of a run: ``opts.frontend``, or for "auto" the default for its sensors.

    With ``imu`` (the log that gives a levelled front end its pitch and roll) of three axes and no
    ``opts.model``: ``bev-dwpvo-ground`` (the shipped levelled model, its steps' forward motion
    refined by the ground tracker and their lateral motion from the no-slip model; over 17
    simulated worlds its chains and graphs drift less than the levelled network's alone,
    experiments/forward_motion/NOTES.md §24). Otherwise ``bev-dwpvo`` (with ``opts.model`` if given).
    """
    if opts.frontend != "auto":
        return opts.frontend
    if not opts.model and imu is not None and imu.three_axis and LEVELLED_MODEL.is_dir():
        return "bev-dwpvo-ground"
    return "bev-dwpvo"


def resolve_model(opts: RunOptions, imu=None) -> str:
    """The model of a run: ``opts.model``, else the shipped model of its front end.

    With ``imu`` (the run's IMU log) of three axes, bev-dwpvo's default is the levelled model.
    """
    if opts.model:
        return opts.model
    opts = replace(opts, frontend=resolve_frontend(opts, imu))
    if opts.frontend == "bev-dwpvo" and imu is not None and imu.three_axis and LEVELLED_MODEL.is_dir():
        return str(LEVELLED_MODEL)
    return str(DEFAULT_MODELS.get(opts.frontend, DEFAULT_MODEL))


def _frame_attitudes(frontend, root, log, source: str, stamps: np.ndarray):
    """Per-frame (pitch, roll) (M, 2) at ``stamps`` (M,) for a front end that lifts each frame at them.

    Integrated from the three-axis gyro ``log`` (named ``source`` in errors), whether or not the
    gyro is also fused in the graph. Returns ``(attitudes, info)``, or ``(None, None)`` for a
    front end that takes images only.
    """
    from bevfg.attitude import BIAS_WINDOW_S, LEAK_S, frame_attitude_from_imu

    if not getattr(frontend, "needs_attitude", False):
        return None, None
    if log is None:
        raise BevfgError(
            f"{root}: the model lifts each frame at the body's pitch and roll, integrated from a "
            "three-axis gyro, and the sequence has no IMU log; give --imu FILE (t, gyro_z, gyro_x, gyro_y) "
            f"or run an image-only model (--model {DEFAULT_MODEL})"
        )
    att = frame_attitude_from_imu(log, stamps, source=source)
    info = {
        "source": source,
        "leak_s": LEAK_S,
        "bias_window_s": BIAS_WINDOW_S,
        "pitch_std_deg": float(np.degrees(att[:, 0].std())),
        "roll_std_deg": float(np.degrees(att[:, 1].std())),
    }
    return att, info


def _edges_csv(edges, stamps: dict[int, float], gt: dict[int, np.ndarray] | None) -> str:
    diag_keys = sorted({k for e in edges for k in e.diagnostics})
    head = ["i", "j", "t_i", "t_j", "x", "y", "theta", "cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt"]
    head += ["score", "ok", *diag_keys]
    if gt is not None:
        head += ["gt_x", "gt_y", "gt_theta"]
    lines = [",".join(head)]
    for e in edges:
        x, y, th = se2_xyt(e.T_ij)
        cov = np.full((3, 3), np.nan) if e.cov is None else np.asarray(e.cov)
        vals = [e.i, e.j, stamps.get(e.i, np.nan), stamps.get(e.j, np.nan), x, y, th]
        vals += [cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2], e.score, int(e.ok)]
        vals += [e.diagnostics.get(k, np.nan) for k in diag_keys]
        if gt is not None:
            if e.i in gt and e.j in gt:
                vals += list(se2_xyt(se2_relative(gt[e.i], gt[e.j])))
            else:
                vals += [np.nan] * 3
        lines.append(",".join(f"{v:.9g}" if isinstance(v, float | np.floating) else str(v) for v in vals))
    return "\n".join(lines) + "\n"


def run_sequence(seq_dir, out, opts: RunOptions | None = None, progress: bool = True, frontend=None) -> RunResult:
    """Run odometry over one sequence directory and write every output into ``out``."""
    opts = opts or RunOptions()
    from bevfg.data import open_sequence
    from bevfg.frontends import make_frontend
    from bevfg.io import read_imu_csv, read_wheel_csv
    from bevfg.pipeline.odometry import Odometry
    from bevfg.pipeline.report import evaluate_run, write_plots, write_report
    from graph.config import load_graph_config

    seq = open_sequence(seq_dir)
    if len(seq) == 0:
        raise InputFileError(seq.root, "sequence has no frames")
    end = len(seq) if opts.end is None else min(opts.end, len(seq))
    if opts.stride < 0 or not 0 <= opts.start < end:
        raise BevfgError(f"bad frame range: start={opts.start} end={end} stride={opts.stride} ({len(seq)} frames)")
    wheel = _load_log(opts.wheel, seq.wheel, read_wheel_csv, "wheel")
    imu = _load_log(opts.imu, seq.imu, read_imu_csv, "imu")
    fused = []
    if wheel is not None:
        fused.append("sensors.wheel=true")
    if imu is not None:
        fused.append("sensors.gyro=true")
    graph_cfg = load_graph_config(opts.graph, (*opts.graph_overrides, *fused))
    # The gyro that gives a levelled front end its pitch and roll: --imu's, else the sequence's own.
    att_log, att_source = (imu, opts.imu) if opts.imu not in ("", "auto") else (seq.imu, f"{seq.root}: its IMU log")
    opts = replace(opts, frontend=resolve_frontend(opts, att_log))
    model = resolve_model(opts, att_log)
    if frontend is None:
        frontend = make_frontend(opts.frontend, camera=seq.camera, model=model, backend=opts.backend)
    stride = opts.stride or int(getattr(frontend, "recommended_stride", 1))
    frames = list(range(opts.start, end, stride))
    if len(frames) < 2:
        raise BevfgError(f"{seq.root}: only {len(frames)} frame(s) in the selected range; need at least 2")
    attitude, attitude_info = _frame_attitudes(frontend, seq.root, att_log, att_source, seq.stamps[frames])
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)

    # 1. The loop: encode once, match with the window, feed the graph(s).
    odo = Odometry(frontend, graph_cfg, wheel=wheel, imu=imu)
    codes_for_plots = {}
    t0 = time.perf_counter()
    for n, k in enumerate(tqdm(frames, desc=f"run {seq.name}", unit="frame", disable=not progress)):
        try:
            image = seq.image(k)
        except InputFileError as e:
            odo.skip(k, str(e))
            continue
        odo.step(image, seq.stamps[k], k, attitude=None if attitude is None else attitude[n])
        if len(codes_for_plots) < opts.match_plots and len(odo.window) >= 2 and k % max(len(frames) // 4, 1) == 0:
            codes_for_plots[k] = odo.last_codes[-2:]
    elapsed = time.perf_counter() - t0
    n_used = len(frames) - len(odo.log.skipped)

    # 2. Trajectories.
    trajs = odo.trajectories()
    gt = seq.gt_trajectory(se2=True)
    if gt is not None:
        gt = gt.select(np.isin(gt.frame_ids, np.array(frames)))
        trajs_out = {**trajs, "gt": gt}
    else:
        trajs_out = dict(trajs)
    for name, tr in trajs_out.items():
        write_kitti_poses(out / f"{name}.txt", tr.poses)
        write_tum(out / f"{name}.tum", tr)
    stamps = {int(k): float(seq.stamps[k]) for k in frames}
    gt_poses = None if gt is None else {int(k): p for k, p in zip(gt.frame_ids, gt.poses, strict=True)}
    atomic_write_text(out / "edges.csv", _edges_csv(odo.log.edges, stamps, gt_poses))

    # 3. Metrics, plots, config, report.
    result = RunResult(out, trajs, frames_per_s=n_used / max(elapsed, 1e-9), skipped=odo.log.skipped)
    results = {}
    if gt is not None:
        metric = bool(getattr(frontend, "metric_scale", True))
        result.metrics, result.table, results = evaluate_run(gt, trajs, lengths=opts.lengths, metric_scale=metric)
    info = {
        "sequence": str(seq.root),
        "frames": len(frames),
        "stride": stride,
        "frames_used": n_used,
        "skipped": [{"frame": k, "reason": r} for k, r in odo.log.skipped],
        "sensor_notes": odo.log.sensor_notes,
        "edges": len(odo.log.edges),
        "edges_beyond_baseline": odo.log.beyond_baseline,
        "frames_per_s": round(result.frames_per_s, 2),
        "frontend": getattr(frontend, "describe", lambda: {"name": opts.frontend})(),
        "fused": fused,
        **({"attitude": attitude_info} if attitude_info else {}),
    }
    atomic_write_text(out / "metrics.json", json.dumps({"run": info, "metrics": result.metrics}, indent=2) + "\n")
    if result.table:
        atomic_write_text(out / "metrics.txt", result.table + "\n")
    save_config({"options": to_dict(replace(opts, model=model)), "graph": to_dict(graph_cfg)}, out / "config.yaml")
    plots = write_plots(out / "plots", gt, trajs, results, frontend, codes_for_plots) if opts.plots else []
    write_report(out, seq, info, result, plots)
    return result
