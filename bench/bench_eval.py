"""Benchmark of bevfg.eval on the real KITTI 00 ground truth (4541 poses).

Prints, side by side in one run (timings on a shared machine are noisy; compare ratios):
- evaluate() with every metric (3-D + SE(2), SE3/Sim3/SE2/Sim2 ATE, D_scale, scale-by-10 m);
- rte_rre() (prefix sums + searchsorted + batched relative poses) against the devkit's
  loop written naively (linear search for every segment's last frame), and their agreement;
- ate() against evo's APE (align + process_data), and their agreement.

Usage: .venv/bin/python bench/bench_eval.py [--gt PATH] [--repeat N]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np

from bevfg.eval import KITTI_LENGTHS, Align, ate, evaluate, rte_rre
from bevfg.geometry import camera_to_body, se3_exp
from bevfg.io import read_kitti_poses
from bevfg.types import Trajectory

DEFAULT_GT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti_gt" / "00.txt"


def perturbed(T: np.ndarray, seed: int = 0) -> np.ndarray:
    """Ground-truth steps with noise and a 5 % scale drift, chained and orthonormalised."""
    rng = np.random.default_rng(seed)
    steps = np.linalg.inv(T[:-1]) @ T[1:]
    steps = steps @ se3_exp(rng.normal(size=(len(steps), 6)) * [0.02, 0.01, 0.01, 5e-4, 2e-3, 5e-4])
    steps[:, :3, 3] *= (1.0 + 0.05 * np.linspace(0, 1, len(steps)))[:, None]
    out = [T[0]]
    for s in steps:
        out.append(out[-1] @ s)
    out = np.array(out)
    U, _, Vt = np.linalg.svd(out[:, :3, :3])
    out[:, :3, :3] = U @ Vt
    return out


def naive_devkit(T_gt: np.ndarray, T_est: np.ndarray, lengths=KITTI_LENGTHS, step: int = 10) -> tuple[float, float]:
    """The devkit's calcSequenceErrors as written there: a linear search per segment."""
    dist = [0.0]
    for i in range(1, len(T_gt)):
        dist.append(dist[-1] + float(np.linalg.norm(T_gt[i, :3, 3] - T_gt[i - 1, :3, 3])))
    t_errs, r_errs = [], []
    for first in range(0, len(T_gt), step):
        for length in lengths:
            last = next((i for i in range(first, len(dist)) if dist[i] > dist[first] + length), -1)
            if last == -1:
                continue
            E = np.linalg.inv(np.linalg.inv(T_est[first]) @ T_est[last]) @ (np.linalg.inv(T_gt[first]) @ T_gt[last])
            r_errs.append(np.arccos(np.clip(0.5 * (np.trace(E[:3, :3]) - 1.0), -1.0, 1.0)) / length)
            t_errs.append(np.linalg.norm(E[:3, 3]) / length)
    return float(np.mean(t_errs) * 100), float(np.mean(r_errs) * 180 / np.pi * 100)


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, default=DEFAULT_GT)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    T_wc = read_kitti_poses(args.gt)
    est_c = perturbed(T_wc)
    stamps = np.arange(len(T_wc)) * 0.1
    gt = Trajectory(stamps, camera_to_body(T_wc))
    est = Trajectory(stamps, camera_to_body(est_c))
    print(f"ground truth: {args.gt} ({len(T_wc)} poses)")

    t_eval, r = _best(lambda: evaluate(gt, est, scale_first_m=10.0), args.repeat)
    print(f"evaluate() all metrics:          {t_eval * 1e3:8.1f} ms   (requirement < 2000 ms)")

    t_vec, rr = _best(lambda: rte_rre(T_wc, est_c), args.repeat)
    t_loop, (rte_l, rre_l) = _best(lambda: naive_devkit(T_wc, est_c), 1)
    rre_v = rr.rre_deg_per_100m
    print(f"rte_rre() vectorised:            {t_vec * 1e3:8.1f} ms   RTE {rr.rte_pct:.6f} %  RRE {rre_v:.6f}")
    print(f"devkit loop, naive:              {t_loop * 1e3:8.1f} ms   RTE {rte_l:.6f} %  RRE {rre_l:.6f}")
    print(
        f"  speed-up {t_loop / t_vec:.0f}x; relative difference RTE {abs(rr.rte_pct / rte_l - 1):.1e}, "
        f"RRE {abs(rr.rre_deg_per_100m / rre_l - 1):.1e}"
    )

    try:
        from evo.core import metrics, trajectory
    except ImportError:
        print("evo not installed: APE comparison skipped")
        return

    def evo_ape():
        ref = trajectory.PoseTrajectory3D(poses_se3=list(gt.poses), timestamps=stamps)
        e = trajectory.PoseTrajectory3D(poses_se3=list(est.poses), timestamps=stamps)
        e = copy.deepcopy(e)
        e.align(ref, correct_scale=True)
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((ref, e))
        return ape.get_statistic(metrics.StatisticsType.rmse)

    t_ours, a = _best(lambda: ate(gt, est, align=Align.SIM3), args.repeat)
    t_evo, rmse = _best(evo_ape, args.repeat)
    print(f"ate(SIM3):                       {t_ours * 1e3:8.1f} ms   RMSE {a.rmse:.9f} m")
    print(f"evo APE (Sim3):                  {t_evo * 1e3:8.1f} ms   RMSE {rmse:.9f} m")
    print(f"  ratio evo/ours {t_evo / t_ours:.1f}x; relative difference {abs(a.rmse / rmse - 1):.1e}")
    print()
    from bevfg.eval import format_table

    print(format_table({"perturbed": r}))


if __name__ == "__main__":
    main()
