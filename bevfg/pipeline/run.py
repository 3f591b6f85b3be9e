"""``bevfg run`` as a function: one recorded sequence in, trajectories, metrics and plots out.

Outputs (one directory; docs/architecture.md):
``raw.txt online.txt smoothed.txt batch.txt`` (KITTI format, SE(2) body poses lifted to
z = 0), the same as ``.tum`` with timestamps, ``frames.txt`` (the sequence frame index of
each pose), ``gt.txt``/``gt.tum`` when the sequence has ground truth (3-D body poses at the
run's frames: the metrics are the devkit's 3-D ones with the planar ones beside them),
``T_body_cam.txt`` (the camera mount, on whose poses the devkit's RTE/RRE are computed),
``visual_smoothed.*``/``visual_batch.*`` (the graph without wheel/gyro)
when sensors are fused, ``edges.csv`` (every relative pose with covariance and
diagnostics), ``metrics.json`` and ``metrics.txt`` (the table), ``plots/*.png``,
``config.yaml`` (resolved options, graph config and model) and ``report.md``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bevfg.config import save_config, to_dict
from bevfg.errors import BevfgError, ConfigError, InputFileError, MissingFileError
from bevfg.geometry import se2_relative, se2_xyt, se3_to_se2
from bevfg.io import atomic_write_text, write_kitti_poses, write_tum
from bevfg.progress import progress_bar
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
    frontend: str = ""  # the front end used (``auto`` resolved; the one switched to, if any)
    frontend_reason: str = ""  # why it was used


def _load_log(spec: str, own, reader, what: str):
    if not spec:
        return None
    if spec == "auto":
        if own is None:
            raise BevfgError(f"--{what} auto: the sequence has no {what} log")
        return own
    return reader(spec)


def check_run_options(opts: RunOptions, where: str = "") -> None:
    """Raise on what is wrong with ``opts`` before any sequence is opened.

    Checks the front end name, the inference backend, the graph config and its overrides
    (loaded once, so an unknown key is an error here rather than in every job of a batch) and
    that the files named by ``model``, ``wheel`` and ``imu`` exist. ``where`` prefixes messages.
    """
    from bevfg.frontends import FRONTENDS
    from graph.config import load_graph_config

    pre = f"{where}: " if where else ""
    if opts.frontend != "auto" and opts.frontend not in FRONTENDS:
        raise ConfigError(f"{pre}unknown front end {opts.frontend!r} (choose from auto, {', '.join(FRONTENDS)})")
    if opts.backend not in ("onnx", "torch"):
        raise ConfigError(f"{pre}unknown inference backend {opts.backend!r} (onnx or torch)")
    try:
        load_graph_config(opts.graph, opts.graph_overrides)
    except BevfgError as e:
        raise ConfigError(f"{pre}{e}") from None
    for what, spec in (("model", opts.model), ("wheel", opts.wheel), ("imu", opts.imu)):
        if spec not in ("", "auto") and not Path(spec).exists():
            raise MissingFileError(spec, f"{what} file" + (f" of {where}" if where else ""))


def resolve_frontend(opts: RunOptions, imu=None) -> str:
    """The front end of a run: ``opts.frontend``, or for "auto" the default for its sensors.

    With ``imu`` (the log that gives a levelled front end its pitch and roll) of three axes and no
    ``opts.model``: ``bev-dwpvo-ground`` (the shipped levelled model, its steps' forward motion
    refined by the ground tracker and their lateral motion from the no-slip model; over 17
    simulated worlds its chains and graphs drift less than the levelled network's alone).
    Otherwise ``bev-dwpvo`` (with ``opts.model`` if given).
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

    if not frontend.needs_attitude:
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


def edges_csv_text(edges, stamps: dict[int, float], gt: dict[int, np.ndarray] | None) -> str:
    diag_keys = sorted({k for e in edges for k in e.diagnostics})
    head = ["i", "j", "t_i", "t_j", "x", "y", "theta", "cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt"]
    head += ["score", "ok", "failure", *diag_keys]
    if gt is not None:
        head += ["gt_x", "gt_y", "gt_theta"]
    lines = [",".join(head)]
    for e in edges:
        x, y, th = se2_xyt(e.T_ij)
        cov = np.full((3, 3), np.nan) if e.cov is None else np.asarray(e.cov)
        vals = [e.i, e.j, stamps.get(e.i, np.nan), stamps.get(e.j, np.nan), x, y, th]
        vals += [cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2], e.score, int(e.ok)]
        vals.append("" if e.failure is None else e.failure.value)
        vals += [e.diagnostics.get(k, np.nan) for k in diag_keys]
        if gt is not None:
            if e.i in gt and e.j in gt:
                vals += list(se2_xyt(se2_relative(gt[e.i], gt[e.j])))
            else:
                vals += [np.nan] * 3
        lines.append(",".join(f"{v:.9g}" if isinstance(v, float | np.floating) else str(v) for v in vals))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class _Setup:
    """What a run resolved before its first frame: the sequence, frames, logs, graph and front end."""

    seq: Any
    opts: RunOptions  # with the front end resolved
    model: str
    frontend: Any
    graph_cfg: Any
    wheel: Any
    imu: Any
    fused: list[str]
    frames: list[int]
    stride: int
    attitude: np.ndarray | None  # (M, 2) pitch and roll per frame, for a front end that needs them
    attitude_info: dict | None
    choice: Any = None  # autoselect.Choice: what --frontend auto chose and why (None: named front end)
    fallback: Any = None  # the geometric front end the run switches to when the learned one fails its check


def _setup(seq_dir, opts: RunOptions, frontend) -> _Setup:
    """Open the sequence, check the frame range, load the logs, resolve the graph config, front end and model."""
    from bevfg.data import open_sequence
    from bevfg.io import read_imu_csv, read_wheel_csv
    from graph.config import load_graph_config

    seq = open_sequence(seq_dir)
    if len(seq) == 0:
        raise InputFileError(seq.root, "sequence has no frames")
    end = len(seq) if opts.end is None else min(opts.end, len(seq))
    if opts.stride < 0 or not 0 <= opts.start < end:
        raise BevfgError(f"bad frame range: start={opts.start} end={end} stride={opts.stride} ({len(seq)} frames)")
    wheel = _load_log(opts.wheel, seq.wheel, read_wheel_csv, "wheel")
    imu = _load_log(opts.imu, seq.imu, read_imu_csv, "imu")
    fused = [f"sensors.{name}=true" for name, log in (("wheel", wheel), ("gyro", imu)) if log is not None]
    graph_cfg = load_graph_config(opts.graph, (*opts.graph_overrides, *fused))
    # The gyro that gives a levelled front end its pitch and roll: --imu's, else the sequence's own.
    att_log, att_source = (imu, opts.imu) if opts.imu not in ("", "auto") else (seq.imu, f"{seq.root}: its IMU log")
    auto = opts.frontend == "auto" and frontend is None
    opts = replace(opts, frontend=resolve_frontend(opts, att_log))
    model = resolve_model(opts, att_log)
    base = _Setup(seq, opts, model, frontend, graph_cfg, wheel, imu, fused, [], 0, None, None)
    if auto:
        return _auto_setup(base, end, att_log, att_source)
    return _with_frontend(base, end, frontend, att_log, att_source)


def _with_frontend(s: _Setup, end: int, frontend, att_log, att_source) -> _Setup:
    """``s`` with its front end built (unless given), its stride, frames and per-frame attitudes."""
    from bevfg.frontends import make_frontend

    if frontend is None:
        frontend = make_frontend(s.opts.frontend, camera=s.seq.camera, model=s.model, backend=s.opts.backend)
    stride = s.opts.stride or int(frontend.recommended_stride)
    frames = list(range(s.opts.start, end, stride))
    if len(frames) < 2:
        raise BevfgError(f"{s.seq.root}: only {len(frames)} frame(s) in the selected range; need at least 2")
    attitude, attitude_info = _frame_attitudes(frontend, s.seq.root, att_log, att_source, s.seq.stamps[frames])
    return replace(s, frontend=frontend, frames=frames, stride=stride, attitude=attitude, attitude_info=attitude_info)


def _auto_setup(s: _Setup, end: int, att_log, att_source) -> _Setup:
    """``--frontend auto``: the learned candidate ``s.opts.frontend`` if its domain and a probe allow, else
    the geometric front end (:mod:`bevfg.pipeline.autoselect`); the choice and its reason kept in ``s.choice``."""
    from bevfg.frontends import make_frontend
    from bevfg.pipeline.autoselect import domain_choice, geometric_frontend, probe_choice

    choice = domain_choice(s.seq, s.opts.frontend, s.model, s.opts.start)
    if not choice.learned:
        geo = replace(s, opts=replace(s.opts, frontend=choice.name), model="", choice=choice)
        return _with_frontend(geo, end, None, att_log, att_source)
    s = _with_frontend(s, end, None, att_log, att_source)
    geometric = make_frontend(geometric_frontend(), camera=s.seq.camera)
    choice = probe_choice(choice, s.seq, s.frames, s.frontend, geometric, s.wheel, s.graph_cfg, s.attitude)
    if not choice.learned:
        geo = replace(s, opts=replace(s.opts, frontend=choice.name), model="", choice=choice)
        return _with_frontend(geo, end, None, att_log, att_source)  # fresh: a front end may keep state
    fallback = make_frontend(geometric.name, camera=s.seq.camera)  # fresh: the run's monitor and switch
    return replace(s, choice=choice, fallback=fallback)


def _odometry_loop(s: _Setup, progress: bool):
    """Encode each frame once, match it with the window, feed the graph(s).

    Returns the :class:`~bevfg.pipeline.odometry.Odometry`, the code pairs kept for match
    plots (frame -> the front end's ``figure_codes``) and the loop's wall time in seconds.
    """
    from bevfg.pipeline.odometry import Odometry

    monitor = s.choice.monitor if s.choice is not None and s.choice.learned else None  # goes on from the probe
    odo = Odometry(s.frontend, s.graph_cfg, wheel=s.wheel, imu=s.imu, monitor=monitor, fallback=s.fallback)
    codes_for_plots = {}
    every = max(len(s.frames) // 4, 1)
    t0 = time.perf_counter()
    for n, k in enumerate(progress_bar(s.frames, desc=f"run {s.seq.name}", unit="frame", disable=not progress)):
        try:
            image = s.seq.image(k)
        except InputFileError as e:
            odo.skip(k, str(e))
            continue
        odo.step(image, s.seq.stamps[k], k, attitude=None if s.attitude is None else s.attitude[n])
        # The figures' codes are kept to the end, so reduced to what a figure draws; none are taken
        # once the run has switched to its fallback (the window then holds the fallback's codes).
        learned = odo.frontend is s.frontend
        if learned and len(codes_for_plots) < s.opts.match_plots and len(odo.window) >= 2 and k % every == 0:
            codes_for_plots[k] = s.frontend.figure_codes(*odo.last_codes[-2:])
    elapsed = time.perf_counter() - t0
    s.frontend.release_memory()  # the encoder's working memory is not needed by the stages after the loop
    return odo, codes_for_plots, elapsed


def write_trajectory_files(out: Path, trajs: dict[str, Trajectory], gt: Trajectory | None) -> None:
    """``NAME.txt`` (KITTI) and ``NAME.tum`` for every trajectory, and ``gt.*`` when given."""
    for name, tr in ({**trajs, "gt": gt} if gt is not None else trajs).items():
        write_kitti_poses(out / f"{name}.txt", tr.poses)
        write_tum(out / f"{name}.tum", tr)


def _write_trajectories(out: Path, s: _Setup, odo) -> tuple[dict[str, Trajectory], Trajectory | None]:
    """Write every trajectory (and ground truth, when the sequence has it), ``frames.txt`` and
    ``edges.csv``.

    Returns the estimated trajectories and the 3-D ground truth at the run's frames (or None).
    """
    from bevfg.eval.report import FRAMES_FILE, write_camera_mount

    trajs = odo.trajectories()
    gt = s.seq.gt_trajectory(se2=False)
    if gt is not None:
        gt = gt.select(np.isin(gt.frame_ids, np.array(s.frames)))
    write_trajectory_files(out, trajs, gt)
    ids = trajs["raw"].frame_ids
    if all(np.array_equal(tr.frame_ids, ids) for tr in trajs.values()):
        atomic_write_text(out / FRAMES_FILE, "".join(f"{int(k)}\n" for k in ids))
    write_camera_mount(out, s.seq.camera.T_body_cam)
    stamps = {int(k): float(s.seq.stamps[k]) for k in s.frames}
    gt_poses = None if gt is None else {int(k): p for k, p in zip(gt.frame_ids, se3_to_se2(gt.poses), strict=True)}
    atomic_write_text(out / "edges.csv", edges_csv_text(odo.log.edges, stamps, gt_poses))
    return trajs, gt


def _run_info(s: _Setup, odo, frames_used: int, frames_per_s: float) -> dict:
    """The ``run`` section of ``metrics.json``: what was run and what happened."""
    return {
        "sequence": str(s.seq.root),
        "frames": len(s.frames),
        "stride": s.stride,
        "frames_used": frames_used,
        "skipped": [{"frame": k, "reason": r} for k, r in odo.log.skipped],
        "sensor_notes": odo.log.sensor_notes,
        "edges": len(odo.log.edges),
        "edges_beyond_baseline": odo.log.beyond_baseline,
        "skip_edges_inflated": odo.log.skip_inflated,
        "skip_edges_rejected": odo.log.skip_rejected,
        "frames_per_s": round(frames_per_s, 2),
        "frontend": s.frontend.describe(),
        "frontend_choice": _choice_info(s, odo),
        "fused": s.fused,
        **({"attitude": s.attitude_info} if s.attitude_info else {}),
    }


def _choice_info(s: _Setup, odo) -> dict:
    """Which front end the run used and why: named, given, or chosen by ``auto`` (and switched while running)."""
    if s.choice is None:
        name = s.frontend.name
        why = "named with --frontend" if name == s.opts.frontend else "given by the caller"
        return {"frontend": name, "reason": why}
    info = {"frontend": s.choice.name, "reason": s.choice.reason, "monitor": odo.monitor_state()}
    sw = odo.log.switched
    if sw:
        info["switched"] = sw
        info["frontend"] = sw["to"]
        info["reason"] = f"{s.choice.name} from the start ({s.choice.reason}); "
        info["reason"] += f"at frame {sw['frame']} switched to {sw['to']}: {sw['reason']}"
    return info


def run_sequence(seq_dir, out, opts: RunOptions | None = None, progress: bool = True, frontend=None) -> RunResult:
    """Run odometry over one sequence directory and write every output into ``out``."""
    from bevfg.pipeline.report import evaluate_run, write_plots, write_report

    s = _setup(seq_dir, opts or RunOptions(), frontend)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)  # plots/ appears with its first plot, not before the loop
    odo, codes_for_plots, elapsed = _odometry_loop(s, progress)
    trajs, gt = _write_trajectories(out, s, odo)
    n_used = len(s.frames) - len(odo.log.skipped)
    result = RunResult(out, trajs, frames_per_s=n_used / max(elapsed, 1e-9), skipped=odo.log.skipped)
    results = {}
    if gt is not None:
        result.metrics, result.table, results = evaluate_run(
            gt, trajs, lengths=s.opts.lengths, metric_scale=s.frontend.metric_scale, T_body_cam=s.seq.camera.T_body_cam
        )
    info = _run_info(s, odo, n_used, result.frames_per_s)
    result.frontend, result.frontend_reason = info["frontend_choice"]["frontend"], info["frontend_choice"]["reason"]
    atomic_write_text(out / "metrics.json", json.dumps({"run": info, "metrics": result.metrics}, indent=2) + "\n")
    if result.table:
        atomic_write_text(out / "metrics.txt", result.table + "\n")
    config = {"options": to_dict(replace(s.opts, model=s.model)), "graph": to_dict(s.graph_cfg)}
    save_config(config, out / "config.yaml")
    plots = write_plots(out / "plots", gt, trajs, results, s.frontend, codes_for_plots) if s.opts.plots else []
    write_report(out, s.seq, info, result, plots)
    return result
