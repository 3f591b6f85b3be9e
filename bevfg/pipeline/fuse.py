"""``bevfg fuse`` as a function: the graph back end alone, on logs and/or a run's saved edges.

Inputs, any of:

- a run directory of ``bevfg run`` (its ``edges.csv``: the front end's relative poses, so
  the graph can be re-run with another config without re-running the network; its
  ``gt.tum`` as ground truth when it has one);
- wheel (vehicle speed) and IMU logs (``bevfg/io/sensors.py``): without edges, dead
  reckoning through the same graph (``sensors.visual`` off, the wheel factors and the gyro);
- a sequence directory, for its frame stamps, its own logs (``--wheel auto``) and its ground
  truth.

The frames are the run's (the frames of ``edges.csv``), else the sequence's, else the ground
truth's stamps, else the span the logs share at ``rate`` Hz. Outputs are those of ``bevfg run``
(trajectories, ``edges.csv``, ``metrics.json``/``metrics.txt`` with ground truth, plots,
``config.yaml``, ``report.md``), written by the same functions.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bevfg.config import save_config, to_dict
from bevfg.errors import BevfgError, InputFileError, require_file
from bevfg.geometry import se2
from bevfg.pipeline.run import RunResult
from bevfg.types import MatchFailure, RelativePose, Trajectory

_EDGE_COLUMNS = ("i", "j", "t_i", "t_j", "x", "y", "theta", "cov_xx", "cov_xy", "cov_xt", "cov_yy", "cov_yt", "cov_tt")


@dataclass(frozen=True)
class FuseOptions:
    """Options of ``bevfg fuse`` (its CLI flags)."""

    run_dir: str = ""  # a bevfg run directory: its edges.csv (and gt.tum)
    sequence: str = ""  # a sequence directory: frame stamps, its own logs ("auto"), ground truth
    wheel: str = ""  # wheel.csv ("auto": the sequence's own log; "" = none)
    imu: str = ""  # imu.csv ("auto": the sequence's own log; "" = none)
    gt: str = ""  # ground truth, TUM file ("" = the run's gt.tum, else the sequence's, else none)
    graph: str = "default"  # graph config name (configs/graph/) or YAML path
    graph_overrides: tuple[str, ...] = ()
    rate: float = 10.0  # Hz: frames of a logs-only fuse without stamps from elsewhere
    lengths: tuple[float, ...] = ()  # RTE segment lengths, metres ("" = automatic)
    plots: bool = True


def read_edges_csv(path: str | Path) -> tuple[list[RelativePose], dict[int, float]]:
    """The relative poses of a run's ``edges.csv`` and the stamp (s) of every frame they name.

    Raises:
        InputFileError: a missing column, a non-numeric value, a frame with two stamps.
    """
    path = require_file(path, "edges.csv")
    edges, stamps = [], {}
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in (*_EDGE_COLUMNS, "ok") if c not in (reader.fieldnames or [])]
        if missing:
            raise InputFileError(path, f"header lacks column(s) {', '.join(missing)}", 1)
        for lineno, row in enumerate(reader, start=2):
            try:
                v = {c: float(row[c]) for c in _EDGE_COLUMNS}
                ok = bool(int(row["ok"]))
                failure = MatchFailure(row["failure"]) if row.get("failure") else None
            except (TypeError, ValueError) as e:
                raise InputFileError(path, f"bad value ({e})", lineno) from None
            i, j = int(v["i"]), int(v["j"])
            for k, t in ((i, v["t_i"]), (j, v["t_j"])):
                if stamps.setdefault(k, t) != t and not (np.isnan(t) and np.isnan(stamps[k])):
                    raise InputFileError(path, f"frame {k} has stamps {stamps[k]} and {t}", lineno)
            c = [v[n] for n in _EDGE_COLUMNS[7:]]
            cov = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
            cov = None if np.all(np.isnan(cov)) else cov
            T = se2(v["x"], v["y"], v["theta"])
            edges.append(RelativePose(i, j, T, cov, float(row.get("score") or 1.0), ok, failure=failure))
    return edges, stamps


def _load_gt(opts: FuseOptions, seq) -> Trajectory | None:
    from bevfg.io import read_tum

    path = opts.gt or (str(Path(opts.run_dir) / "gt.tum") if opts.run_dir else "")
    if path and (opts.gt or Path(path).is_file()):
        return read_tum(path)  # 3-D, scored as bevfg run scores it (the devkit's protocol, planar beside)
    return seq.gt_trajectory(se2=False) if seq is not None else None


def _camera_mount(opts: FuseOptions, seq) -> np.ndarray | None:
    """The camera mount (4, 4) the devkit's RTE is scored on: the sequence's, else the run's."""
    from bevfg.eval.report import read_camera_mount

    if seq is not None:
        return seq.camera.T_body_cam
    return read_camera_mount(opts.run_dir) if opts.run_dir else None


def _log(spec: str, seq, attr: str, reader, what: str):
    if not spec:
        return None
    if spec == "auto":
        own = getattr(seq, attr, None) if seq is not None else None
        if own is None:
            raise BevfgError(f"--{what} auto needs --sequence with its own {what} log")
        return own
    return reader(spec)


def _frame_stamps(opts, edge_stamps, seq, gt, logs) -> np.ndarray:
    """(N,) stamps of the frames to fuse (see the module docstring)."""
    if edge_stamps:
        return np.array([edge_stamps[k] for k in sorted(edge_stamps)])
    if seq is not None:
        return np.asarray(seq.stamps, dtype=np.float64)
    if gt is not None:
        return np.asarray(gt.stamps, dtype=np.float64)
    t0 = max(float(log.t[0]) for log in logs)
    t1 = min(float(log.t[-1]) for log in logs)
    if opts.rate <= 0 or t1 <= t0:
        raise BevfgError(f"the logs share no time span at {opts.rate} Hz ([{t0}, {t1}] s)")
    return t0 + np.arange(int(np.floor((t1 - t0) * opts.rate + 1e-9)) + 1) / opts.rate


def _increments(wheel, imu, use_gyro: bool, t0: float, t1: float, cfg, notes: list[str]):
    """Wheel and gyro increments over [t0, t1] (None where not given or not used).

    A log that cannot give its increment (too short, a gap over ``max_gap``) adds a note and
    the smoother bridges the frame. The gyro shapes a speed-only wheel log's arcs either way.
    """
    from graph.measurements import integrate_gyro, integrate_wheel

    w = g = None
    try:
        if wheel is not None:
            w = integrate_wheel(wheel, t0, t1, cfg, imu)
    except BevfgError as e:
        notes.append(f"wheel [{t0:.3f}, {t1:.3f}]: {e}")
    try:
        if imu is not None and use_gyro:
            g = integrate_gyro(imu, t0, t1, cfg)
    except BevfgError as e:
        notes.append(f"gyro [{t0:.3f}, {t1:.3f}]: {e}")
    return w, g


def fuse_frames(cfg, frames, stamps, edges, wheel=None, imu=None, visual_baseline=True):
    """Feed the graph frame by frame -> (trajectories, smoother, sensor notes).

    Args:
        cfg: the GraphConfig.
        frames: (N,) frame ids, increasing; stamps: (N,) s.
        edges: RelativePose(i, j) in frame ids (those not between two of ``frames`` are left out).
        wheel, imu: the logs (None = not given).
        visual_baseline: with edges and a fused sensor, also the visual-only graph's
            ``visual_smoothed`` and ``visual_batch``.
    Returns:
        {raw, online, smoothed, batch[, visual_smoothed, visual_batch]} with the frame ids.
    """
    from graph.smoother import SlidingWindowSmoother

    key = {int(k): n for n, k in enumerate(frames)}
    by_j: dict[int, list[RelativePose]] = {}
    for e in edges:
        if e.i in key and e.j in key:
            by_j.setdefault(key[e.j], []).append(replace(e, i=key[e.i], j=key[e.j]))
    label = dict(enumerate(int(k) for k in frames)).__getitem__
    main = SlidingWindowSmoother(cfg, frame_label=label)
    fusing = (wheel is not None and cfg.sensors.wheel) or (imu is not None and cfg.sensors.gyro)
    sensors = replace(cfg.sensors, wheel=False, gyro=False)
    vis = None
    if fusing and edges and cfg.sensors.visual and visual_baseline:
        vis = SlidingWindowSmoother(replace(cfg, sensors=sensors), frame_label=label, log_warnings=False)
    notes: list[str] = []
    for n, t in enumerate(stamps):
        w = g = None
        if n:
            w, g = _increments(wheel, imu, cfg.sensors.gyro, stamps[n - 1], t, cfg, notes)
        visual = by_j.get(n, []) if cfg.sensors.visual else []
        main.add_frame(n, float(t), visual=visual, wheel=w, gyro=g)
        if vis is not None:
            bridge = w if cfg.sensors.wheel_bridges_gaps and not visual else None
            vis.add_frame(n, float(t), visual=visual, wheel=bridge)
    out = {"raw": main.raw_chain(), "online": main.online(), "smoothed": main.smoothed(), "batch": main.batch()}
    if vis is not None:
        out["visual_smoothed"], out["visual_batch"] = vis.smoothed(), vis.batch()
    ids = np.asarray(frames, dtype=np.int64)
    return {n: Trajectory(tr.stamps, tr.poses, ids[tr.frame_ids]) for n, tr in out.items()}, main, notes


def fuse(out, opts: FuseOptions) -> RunResult:
    """Run the back end on ``opts``' inputs and write the outputs of ``bevfg run`` into ``out``."""
    from bevfg.data import open_sequence
    from bevfg.io import atomic_write_text, read_imu_csv, read_wheel_csv
    from bevfg.pipeline.report import evaluate_run, write_plots, write_report
    from bevfg.pipeline.run import edges_csv_text, write_trajectory_files
    from graph.config import load_graph_config

    seq = open_sequence(opts.sequence) if opts.sequence else None
    edges, edge_stamps = read_edges_csv(Path(opts.run_dir) / "edges.csv") if opts.run_dir else ([], {})
    wheel = _log(opts.wheel, seq, "wheel", read_wheel_csv, "wheel")
    imu = _log(opts.imu, seq, "imu", read_imu_csv, "imu")
    if not edges and wheel is None:
        raise BevfgError("nothing to fuse: give a run directory with edges.csv, or a wheel (speed) log")
    sensors = [f"sensors.{n}=true" for n, log in (("wheel", wheel), ("gyro", imu)) if log is not None]
    sensors.append(f"sensors.visual={'true' if edges else 'false'}")
    cfg = load_graph_config(opts.graph, (*sensors, *opts.graph_overrides))  # --set wins (sensors.visual=false)
    gt = _load_gt(opts, seq)
    stamps = _frame_stamps(opts, edge_stamps, seq, gt, [log for log in (wheel, imu) if log is not None])
    frames = sorted(edge_stamps) if edge_stamps else list(range(len(stamps)))
    t_start = time.perf_counter()
    trajs, smoother, notes = fuse_frames(cfg, frames, stamps, edges, wheel, imu)
    elapsed = time.perf_counter() - t_start
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)  # plots/ appears with its first plot
    write_trajectory_files(out, trajs, gt)
    stamp_of = dict(zip((int(k) for k in frames), (float(t) for t in stamps), strict=True))
    atomic_write_text(out / "edges.csv", edges_csv_text(edges, stamp_of, None))
    result = RunResult(out, trajs, frames_per_s=len(frames) / max(elapsed, 1e-9))
    results = {}
    if gt is not None:
        result.metrics, result.table, results = evaluate_run(
            gt, trajs, lengths=opts.lengths, T_body_cam=_camera_mount(opts, seq)
        )
    inputs = {"run_dir": opts.run_dir, "sequence": opts.sequence, "wheel": opts.wheel, "imu": opts.imu}
    info = {
        "inputs": inputs,
        "frames": len(frames),
        "frames_used": len(frames),
        "skipped": [],
        "sensor_notes": notes,
        "edges": len(edges),
        "edges_beyond_baseline": 0,
        "frames_per_s": round(result.frames_per_s, 2),
        "frontend": f"none: the edges.csv of {opts.run_dir}" if edges else "none (dead reckoning)",
        "fused": sensors,
        "graph_stats": to_dict(smoother.stats),
    }
    atomic_write_text(out / "metrics.json", json.dumps({"run": info, "metrics": result.metrics}, indent=2) + "\n")
    if result.table:
        atomic_write_text(out / "metrics.txt", result.table + "\n")
    save_config({"options": to_dict(opts), "graph": to_dict(cfg)}, out / "config.yaml")
    plots = write_plots(out / "plots", gt, trajs, results, None, {}) if opts.plots else []
    given = ", ".join(f"{k} `{v}`" for k, v in inputs.items() if v)
    write_report(out, seq, info, result, plots, title="# bevfg fuse", source=f"- inputs: {given}")
    return result
