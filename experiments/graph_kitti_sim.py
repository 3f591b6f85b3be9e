"""KITTI-00 back-end study: raw chain vs fixed-lag vs batch vs batch+wheel, kernel on/off, NEES.

The real KITTI 00 ground truth (camera poses) is projected to SE(2) body poses; visual
edges (K = 3) are drawn from their stated covariance with a fraction of gross outliers,
wheel odometry is simulated with a scale error (graph/simulate.py). Every variant runs
on the same draws and is scored with :func:`bevfg.eval.evaluate`. Consistency: the NEES
of each frame's fixed-lag estimate when it leaves the window, against its marginal
covariance, averaged over frames and Monte-Carlo runs.

    .venv/bin/python -m experiments.graph_kitti_sim                      # full 4541 poses
    .venv/bin/python -m experiments.graph_kitti_sim --frames 600 --runs 3 --out /tmp/study.md
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bevfg.eval import evaluate, format_table
from bevfg.geometry import body_from_camera_trajectory, se2_inverse, se2_log
from bevfg.io import read_kitti_poses, read_times
from bevfg.types import Trajectory
from graph.config import GraphConfig, RobustKernel, load_graph_config
from graph.measurements import integrate_wheel
from graph.simulate import VisualSimConfig, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

REPO = Path(__file__).resolve().parents[1]
DEFAULT_GT = REPO.parent / "shared" / "data" / "kitti_gt" / "00.txt"

#: Wheel simulation (matches configs/graph/wheel.yaml's noise, plus the true scale error).
WHEEL_SIM = dict(rate=100.0, sigma_along=0.02, sigma_yaw_per_m=0.002, sigma_yaw_per_rad=0.05)


def load_kitti_se2(gt_path: Path, frames: int | None) -> Trajectory:
    """SE(2) body ground truth (and stamps) of a KITTI pose file (times beside it as NN_times.txt)."""
    T_wc = read_kitti_poses(gt_path)
    times_path = gt_path.with_name(gt_path.stem + "_times.txt")
    stamps = read_times(times_path) if times_path.is_file() else np.arange(len(T_wc)) * 0.1
    n = len(T_wc) if frames is None else min(frames, len(T_wc))
    return Trajectory(stamps[:n], body_from_camera_trajectory(T_wc[:n]))


def run_variant(
    cfg: GraphConfig, gt: Trajectory, edges, wheel, desc: str, quiet: bool = False
) -> tuple[SlidingWindowSmoother, float]:
    """Feed every frame; returns the smoother and the mean add_frame time (ms)."""
    s = SlidingWindowSmoother(cfg, T_w0=gt.poses[0])
    t_total = 0.0
    for k in tqdm(range(len(gt)), desc=desc, leave=False, disable=quiet):
        w = wheel[k] if wheel is not None else None
        t0 = time.perf_counter()
        s.add_frame(k, gt.stamps[k], edges[k], wheel=w)
        t_total += time.perf_counter() - t0
    return s, 1e3 * t_total / len(gt)


def nees_leaving(s: SlidingWindowSmoother, gt: np.ndarray) -> np.ndarray:
    """NEES (N,) of each frame's estimate when it left the window (window frames excluded)."""
    sm = s.smoothed()
    window = set(s.window_ids())
    out = []
    for idx, k in enumerate(sm.frame_ids):
        if k in window or k == sm.frame_ids[0]:
            continue
        e = se2_log(se2_inverse(sm.poses[idx]) @ gt[idx])  # local error, GTSAM's tangent
        out.append(float(e @ np.linalg.solve(s.marginal_covariance(int(k)), e)))
    return np.array(out)


def study(gt: Trajectory, vis_cfg: VisualSimConfig, args) -> tuple[str, dict, dict]:
    """Every variant on one draw of visual edges and wheel odometry; returns (table, counts, timing)."""
    rng = np.random.default_rng(args.seed)
    edges, outlier = simulate_visual_edges(gt.poses, vis_cfg, rng)
    wlog = simulate_wheel_log(gt.stamps, gt.poses, rng, scale_error=args.wheel_scale, **WHEEL_SIM)
    wheel_cfg = load_graph_config("wheel")
    allowance_cfg = load_graph_config("wheel", ["wheel.scale_model=allowance"])

    def increments(cfg: GraphConfig) -> list:
        return [None] + [integrate_wheel(wlog, gt.stamps[k - 1], gt.stamps[k], cfg) for k in range(1, len(gt))]

    wheel = increments(wheel_cfg)
    variants = {
        "huber": (load_graph_config("default"), None),
        "cauchy": (load_graph_config("default", ["visual.kernel=cauchy"]), None),
        "no kernel": (load_graph_config("no_kernel"), None),
        "huber+wheel": (wheel_cfg, wheel),
        "huber+wheel, scale allowance": (allowance_cfg, increments(allowance_cfg)),
        "cauchy+wheel": (load_graph_config("wheel", ["visual.kernel=cauchy"]), wheel),
    }
    rows, timing = {}, {}
    for name, (cfg, w) in variants.items():
        s, timing[name] = run_variant(cfg, gt, edges, w, name)
        if name == "huber":
            rows["raw chain"] = evaluate(gt, s.raw_chain(), planar=True)
        if name in ("huber", "cauchy"):
            rows[f"online ({name})"] = evaluate(gt, s.online(), planar=True)
        rows[f"fixed-lag ({name})"] = evaluate(gt, s.smoothed(), planar=True)
        rows[f"batch ({name})"] = evaluate(gt, s.batch(), planar=True)
    counts = {"outliers": int(outlier.sum()), "edges": int(sum(len(e) for e in edges))}
    return format_table(rows), counts, timing


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gt", type=Path, default=DEFAULT_GT, help="KITTI pose file (camera-0 poses)")
    ap.add_argument("--frames", type=int, default=None, help="use the first N poses (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--outliers", type=float, default=0.02, help="fraction of gross visual outliers")
    ap.add_argument("--wheel-scale", type=float, default=0.02, help="true wheel scale error")
    ap.add_argument("--runs", type=int, default=20, help="Monte-Carlo runs per NEES setting")
    ap.add_argument("--nees-frames", type=int, default=300, help="poses per NEES run")
    ap.add_argument("--out", type=Path, default=None, help="also write the report (markdown) here")
    args = ap.parse_args(argv)

    gt = load_kitti_se2(args.gt, args.frames)
    vis_cfg = VisualSimConfig(K=3, outlier_rate=args.outliers)
    length = float(np.linalg.norm(np.diff(gt.poses[:, :2, 2], axis=0), axis=1).sum())
    lines = [
        f"KITTI {args.gt.stem}: {len(gt)} poses projected to SE(2) body poses, {length:.0f} m, seed {args.seed}",
        f"visual: K={vis_cfg.K}, sigma = {vis_cfg.base} + {vis_cfg.per_metre}/m + {vis_cfg.per_rad}/rad "
        f"(m, m, rad), outliers: +{vis_cfg.outlier_translation} m in a random direction and "
        f"+-{vis_cfg.outlier_rotation} rad",
        f"wheel: true scale error {args.wheel_scale:.0%}, noise {WHEEL_SIM}",
    ]
    for rate in (args.outliers, 0.0):
        table, stats, timing = study(gt, dataclasses.replace(vis_cfg, outlier_rate=rate), args)
        lines += [
            "",
            f"### {rate:.0%} gross outliers ({stats['outliers']} of {stats['edges']} visual edges)",
            "",
            "```",
            table,
            "```",
            "",
            "Mean add_frame time (ms/frame, incl. Python): " + ", ".join(f"{k} {v:.2f}" for k, v in timing.items()),
        ]

    # Consistency: NEES of window-final estimates, Monte Carlo on the first poses.
    n_nees = min(args.nees_frames, len(gt))
    gt_n = gt.select(slice(0, n_nees))
    default = load_graph_config("default")
    lines += ["", f"### NEES of window-final poses ({n_nees} poses x {args.runs} runs; expected 3)", ""]
    pct = f"{args.outliers:.0%}"
    settings = [
        ("no outliers, no kernel", 0.0, RobustKernel.NONE),
        ("no outliers, Huber", 0.0, RobustKernel.HUBER),
        ("no outliers, Cauchy", 0.0, RobustKernel.CAUCHY),
        (f"{pct} outliers, Huber", args.outliers, RobustKernel.HUBER),
        (f"{pct} outliers, Cauchy", args.outliers, RobustKernel.CAUCHY),
    ]
    for label, rate, kernel in settings:
        cfg = dataclasses.replace(
            default, record_covariance=True, visual=dataclasses.replace(default.visual, kernel=kernel)
        )
        v = []
        for r in tqdm(range(args.runs), desc=f"NEES {label}", leave=False):
            sim_r = dataclasses.replace(vis_cfg, outlier_rate=rate)
            e_r, _ = simulate_visual_edges(gt_n.poses, sim_r, np.random.default_rng(1000 + r))
            s, _ = run_variant(cfg, gt_n, e_r, None, "", quiet=True)
            v.append(nees_leaving(s, gt_n.poses).mean())
        v = np.array(v)
        se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
        lines.append(
            f"- {label}: mean {v.mean():.2f} +- {se:.2f} (standard error over runs), "
            f"median run {np.median(v):.2f}, runs above 6: {int(np.sum(v > 6))}"
        )
    report = "\n".join(lines)
    print(report)
    if args.out is not None:
        args.out.write_text(report + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
