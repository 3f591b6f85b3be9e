"""Benchmark of bevfg.eval on the real KITTI 00 ground truth (4541 poses).

Prints, side by side in one run (timings on a shared machine are noisy; compare ratios):
- evaluate() with every metric (3-D + SE(2), SE3/Sim3/SE2/Sim2 ATE, D_scale, scale-by-10 m);
- rte_rre() (prefix sums + searchsorted + batched relative poses) against the devkit's
  loop written naively (linear search for every segment's last frame), and their agreement;
- ate() against evo's APE (align + process_data), and their agreement;
- reading a trajectory file (bevfg.io.read_trajectory) against np.loadtxt;
- ``bevfg eval GT EST`` as a whole process against bench/ref_eval_loadtxt.py (the devkit's
  RTE/RRE and an SE(3) ATE in a few lines of numpy, files read with np.loadtxt), run
  alternately, best of N each, as a ratio.

Usage: .venv/bin/python bench/bench_eval.py [--gt PATH] [--repeat N]
"""

from __future__ import annotations

import argparse
import copy
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bevfg.eval import KITTI_LENGTHS, Align, ate, evaluate, rte_rre
from bevfg.geometry import camera_to_body, se3_exp
from bevfg.io import read_kitti_poses, read_trajectory, write_kitti_poses
from bevfg.types import Trajectory

REPO = Path(__file__).resolve().parents[1]
DEFAULT_GT = REPO.parent / "shared" / "data" / "kitti_gt" / "00.txt"
REFERENCE = Path(__file__).resolve().parent / "ref_eval_loadtxt.py"
FLAGS = ("--camera-frame", "--est-camera-frame")  # both files are KITTI camera-0 poses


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


def _run_child(cmd: list[str], env: dict) -> tuple[float, float]:
    """(wall, CPU) seconds of one child process; CPU = user + system, less sensitive to load."""
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def process_times(gt_file: Path, est_poses: np.ndarray, repeat: int) -> None:
    """Whole-process time of ``bevfg eval`` and of the np.loadtxt reference, alternated, best of
    ``repeat`` each after one warm-up run. Bytecode is cached (in a temporary directory) as in a
    normal install, even where PYTHONDONTWRITEBYTECODE is set."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PYTHONPYCACHEPREFIX": tmp}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        est_file = write_kitti_poses(Path(tmp) / "perturbed.txt", est_poses)
        cmds = {
            "bevfg eval": [sys.executable, "-m", "bevfg", "eval", str(gt_file), str(est_file), *FLAGS],
            "reference": [sys.executable, str(REFERENCE), str(gt_file), str(est_file)],
        }
        best = {name: [np.inf, np.inf] for name in cmds}
        for n in range(repeat + 1):
            for name, cmd in cmds.items():
                wall, cpu = _run_child(cmd, env)
                if n:  # the first round compiles the bytecode
                    best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
    (w_ev, c_ev), (w_ref, c_ref) = best["bevfg eval"], best["reference"]
    print(f"whole process, bevfg eval:       {w_ev * 1e3:8.0f} ms wall, {c_ev * 1e3:.0f} ms CPU ({' '.join(FLAGS)})")
    print(f"whole process, np.loadtxt ref.:  {w_ref * 1e3:8.0f} ms wall, {c_ref * 1e3:.0f} ms CPU ({REFERENCE.name})")
    print(f"  ratio bevfg eval / reference: wall {w_ev / w_ref:.2f}, CPU {c_ev / c_ref:.2f}")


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

    t_read, _ = _best(lambda: read_trajectory(args.gt), args.repeat)
    t_np, _ = _best(lambda: np.loadtxt(args.gt), args.repeat)
    ratio = t_read / t_np
    print(
        f"read_trajectory():               {t_read * 1e3:8.1f} ms   np.loadtxt {t_np * 1e3:.1f} ms, ratio {ratio:.2f}"
    )
    process_times(args.gt, est_c, args.repeat)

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
