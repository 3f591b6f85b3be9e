"""Per-frame cost of SlidingWindowSmoother.add_frame, and how it grows with the window and K.

Every setting runs in this one process on the same simulated edges (KITTI 00 ground
truth when ../shared/data is there, else a synthetic loop), interleaved over several
repeats so machine load affects them alike; ratios are to the reference setting
(window 20, K = 3, incremental). Target: <= 2 ms per frame for the reference.

    .venv/bin/python bench/bench_graph.py            # 1000 frames, 3 repeats
    .venv/bin/python bench/bench_graph.py --frames 500 --repeats 2
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

from bevfg.geometry import body_from_camera_trajectory, se2
from bevfg.io import read_kitti_poses
from graph.config import GraphConfig, SmootherKind
from graph.simulate import VisualSimConfig, simulate_visual_edges
from graph.smoother import SlidingWindowSmoother

KITTI00 = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_gt" / "00.txt"
REFERENCE = (20, 3, SmootherKind.INCREMENTAL)


def trajectory(frames: int) -> tuple[np.ndarray, str]:
    if KITTI00.is_file():
        return body_from_camera_trajectory(read_kitti_poses(KITTI00)[:frames]), f"KITTI 00 first {frames} poses"
    a = np.linspace(0, 4 * np.pi, frames)
    return se2(30 * np.sin(a), 30 * (1 - np.cos(a)), a), f"synthetic loop, {frames} poses"


def time_setting(poses, edges, window: int, K: int, kind: SmootherKind) -> tuple[float, float]:
    """Mean add_frame wall and process-CPU time in ms over the frames after the window has filled."""
    cfg = GraphConfig(window=window, max_visual_edges=K, smoother=kind)
    s = SlidingWindowSmoother(cfg, T_w0=poses[0])
    times, cpu = [], []
    for k in range(len(poses)):
        t0, c0 = time.perf_counter(), time.process_time()
        s.add_frame(k, 0.1 * k, edges[k])
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * float(np.mean(times[window:])), 1e3 * float(np.mean(cpu[window:]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)

    poses, source = trajectory(args.frames)
    Kmax = 8
    edges, _ = simulate_visual_edges(poses, VisualSimConfig(K=Kmax, outlier_rate=0.02), np.random.default_rng(0))
    settings = [REFERENCE]
    settings += [(w, 3, SmootherKind.INCREMENTAL) for w in (5, 10, 40, 80, 160)]
    settings += [(20, K, SmootherKind.INCREMENTAL) for K in (1, 2, 5, 8)]
    settings += [(w, 3, SmootherKind.BATCH) for w in (10, 20, 40)]
    results: dict[tuple, list[tuple[float, float]]] = {s: [] for s in settings}
    for _ in range(args.repeats):
        for st in settings:
            results[st].append(time_setting(poses, edges, *st))
    # The median over repeats damps a repeat disturbed by other work on the machine.
    ms = {st: np.median(np.array(v), axis=0) for st, v in results.items()}
    ref, ref_cpu = ms[REFERENCE]
    print(f"add_frame cost, {source}, 2 % outliers, Huber kernel, {args.repeats} repeats (median)")
    print(f"{'smoother':<12} {'window':>6} {'K':>3} {'wall ms':>8} {'cpu ms':>7} {'ratio':>6}")
    for (w, K, kind), (v, c) in ms.items():
        print(f"{kind.value:<12} {w:>6} {K:>3} {v:>8.3f} {c:>7.3f} {c / ref_cpu:>6.2f}")
    verdict = "meets" if ref <= 2.0 else "MISSES"
    print(
        f"reference (window 20, K 3, incremental): {ref:.3f} ms/frame wall, {ref_cpu:.3f} ms CPU "
        f"-> {verdict} the 2 ms target (wall)"
    )
    print("ratio = CPU time / reference CPU time (CPU time is less disturbed by other load on the machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
