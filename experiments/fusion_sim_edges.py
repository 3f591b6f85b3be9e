"""Fusion on a simulator drive with visual edges simulated from its ground truth.

The drive's own logs (``wheel.csv``: v and omega from two wheels with scale error,
asymmetry, noise and slip; ``imu.csv``: a gyro with bias, bias random walk and noise) are
fused with visual edges drawn from the ground truth at the front end's frame stride:
``--forward`` (fraction of the baseline) and ``--yaw`` (degrees) noise per edge, a
``--outliers`` fraction of gross outliers (1-5 m, 0.1-0.5 rad), stated covariances equal
to the inliers' true ones. Each variant goes through :func:`bevfg.pipeline.fuse.fuse_frames`
(the loop of ``bevfg fuse``) and is scored in SE(2) (RTE/RRE over the drive's automatic
segment lengths, final position drift from the first pose)::

    .venv/bin/python -m experiments.fusion_sim_edges data/sim/sequences/90 --seeds 0 1 2

Prints one table per sequence (the mean over the seeds) and, per fused output, whether it
is at least as good as the best single source (dead reckoning or the visual graph's output
of the same kind) on RTE and final drift, and at least as good as the visual graph on RRE.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from bevfg.data import open_sequence
from bevfg.eval import evaluate
from bevfg.geometry import se2_inverse
from bevfg.pipeline.fuse import fuse_frames
from bevfg.types import Trajectory, WheelLog
from graph.config import load_graph_config
from graph.simulate import VisualSimConfig, simulate_visual_edges

#: (row name, graph config, wheel: "wheel" | "speed" | "", gyro, overrides, outputs, single source)
VARIANTS = [
    ("dead reckoning: wheel v + omega", "wheel", "wheel", False, ("sensors.visual=false",), ("batch",), True),
    ("dead reckoning: speed + gyro", "wheel_gyro", "speed", True, ("sensors.visual=false",), ("batch",), True),
    ("visual raw chain", "default", "", False, (), ("raw",), False),
    ("visual graph", "default", "", False, (), ("online", "batch"), True),
    ("visual + wheel", "wheel", "wheel", False, (), ("online", "batch"), False),
    ("visual + gyro", "wheel_gyro", "", True, (), ("online", "batch"), False),
    ("visual + wheel + gyro", "wheel_gyro", "wheel", True, (), ("online", "batch"), False),
    ("visual + speed + gyro", "wheel_gyro", "speed", True, (), ("online", "batch"), False),
]


@dataclass(frozen=True)
class Drive:
    """One drive at the front end's stride: (N,) stamps, (N, 3, 3) true poses, its logs."""

    stamps: np.ndarray
    gt: np.ndarray
    wheel: WheelLog
    speed: WheelLog
    imu: object
    length_m: float


def load_drive(path: str, stride: int) -> Drive:
    """The sequence's frames at ``stride``, its SE(2) ground truth and its logs."""
    seq = open_sequence(path)
    gt = seq.gt_trajectory(se2=True)
    idx = np.arange(0, len(gt), stride)
    poses = gt.poses[idx]
    length = float(np.sum(np.hypot(*np.diff(poses[:, :2, 2], axis=0).T)))
    speed = WheelLog(seq.wheel.t, seq.wheel.v, None)
    return Drive(np.asarray(gt.stamps)[idx], poses, seq.wheel, speed, seq.imu, length)


def synthetic_drive(seed: int, seconds: float = 35.0, stride_s: float = 0.3) -> Drive:
    """A drive without images: a route of turns and speed changes, the simulator's sensor logs.

    The route: speed 4-8 m/s and a yaw rate of 0 or +-0.25 rad/s held for 2-5 s at a time,
    integrated at 100 Hz; frames every ``stride_s`` s. The logs come from
    :func:`bevfg.sim.sensors.simulate_sensors` with the simulator's sensor config (wheel
    scale error, left/right asymmetry, slip, gyro bias and its random walk).
    """
    from bevfg.geometry import se2
    from bevfg.sim.config import SensorConfig
    from bevfg.sim.sensors import simulate_sensors

    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 100) + 1) / 100.0
    v, w = np.empty_like(t), np.empty_like(t)
    k = 0
    while k < len(t):
        n = int(rng.uniform(2.0, 5.0) * 100)
        v[k : k + n] = rng.uniform(4.0, 8.0)
        w[k : k + n] = rng.choice([0.0, 0.25, -0.25])
        k += n
    v = np.convolve(np.pad(v, 50, mode="edge"), np.ones(101) / 101, "valid")  # smooth speed changes
    th = np.concatenate([[0.0], np.cumsum(w[:-1] * 0.01)])
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum((v[:-1] * 0.01)[:, None] * np.c_[np.cos(th), np.sin(th)][:-1], 0)])
    wheel, imu, _ = simulate_sensors(t, v, w, w, SensorConfig(), 1.6, rng)
    idx = np.arange(0, len(t), round(stride_s * 100))
    poses = se2(xy[idx, 0], xy[idx, 1], th[idx])
    length = float(np.sum(np.hypot(*np.diff(poses[:, :2, 2], axis=0).T)))
    return Drive(t[idx], poses, wheel, WheelLog(wheel.t, wheel.v, None), imu, length)


def visual_sim(forward: float, yaw_deg: float, outliers: float) -> VisualSimConfig:
    """Edge noise: ``forward`` of the baseline and 2 cm forward, 1 % + 2 cm lateral, ``yaw_deg`` of yaw."""
    return VisualSimConfig(
        base=(0.02, 0.02, np.radians(yaw_deg)),
        per_metre=(forward, 0.01, 0.0),
        per_rad=(0.05, 0.05, 0.0),
        outlier_rate=outliers,
    )


def final_drift(est: np.ndarray, gt: np.ndarray) -> float:
    """Final position error (m) of (N, 3, 3) poses, both expressed from their first pose."""
    e = se2_inverse(est[0]) @ est[-1]
    g = se2_inverse(gt[0]) @ gt[-1]
    return float(np.hypot(*(e[:2, 2] - g[:2, 2])))


def score(drive: Drive, tr: Trajectory) -> tuple[float, float, float]:
    """(RTE %, RRE °/100 m, final drift m) of one output against the drive's SE(2) truth."""
    gt = Trajectory(drive.stamps, drive.gt, np.arange(len(drive.stamps)))
    row = evaluate(gt, tr, associate="time", tol=1e-3, planar=True).row()
    return row["rte_pct"], row["rre_deg_per_100m"], final_drift(tr.poses, drive.gt)


def run_variants(drive: Drive, edges: list, overrides=(), only=()) -> dict[tuple[str, str], tuple[float, float, float]]:
    """{(variant, output): (RTE, RRE, drift)} for every row of :data:`VARIANTS` (those named in ``only``)."""
    flat = [e for es in edges for e in es]
    frames = np.arange(len(drive.stamps))
    out = {}
    for name, graph, wheel, gyro, sets, outputs, _ in VARIANTS:
        if only and name not in only:
            continue
        log = {"wheel": drive.wheel, "speed": drive.speed}.get(wheel)
        on = [f"sensors.wheel={str(log is not None).lower()}", f"sensors.gyro={str(gyro).lower()}"]
        cfg = load_graph_config(graph, (*on, *sets, *overrides))
        visual = flat if cfg.sensors.visual else []
        trajs, _, _ = fuse_frames(cfg, frames, drive.stamps, visual, log, drive.imu if gyro else None, False)
        for o in outputs:
            out[(name, o)] = score(drive, trajs[o])
    return out


def verdict(res: dict) -> list[str]:
    """Each fused output against the single sources' outputs of the same kind.

    Online (causal) rows are held to dead reckoning and the visual graph's online output,
    batch rows to dead reckoning and the visual graph's batch output: RTE and final drift
    at least as good as the best of them, RRE at least as good as the visual graph's.
    """
    dr = [k for k in res if k[0].startswith("dead reckoning")]
    lines = []
    for k, (rte, rre, drift) in res.items():
        if not k[0].startswith("visual +"):
            continue
        single = [*dr, ("visual graph", k[1])]
        best_rte = min(res[s][0] for s in single)
        best_drift = min(res[s][2] for s in single)
        vis_rre = res[("visual graph", k[1])][1]
        ok = [rte <= best_rte + 5e-3, drift <= best_drift + 5e-3, rre <= vis_rre + 5e-3]
        lines.append(
            f"{k[0]} ({k[1]}): RTE {'ok' if ok[0] else 'WORSE'} ({rte:.2f} vs {best_rte:.2f}), "
            f"drift {'ok' if ok[1] else 'WORSE'} ({drift:.2f} vs {best_drift:.2f}), "
            f"RRE {'ok' if ok[2] else 'WORSE'} ({rre:.2f} vs visual {vis_rre:.2f})"
        )
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--stride", type=int, default=3, help="frames between the fused frames (the front end's)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--forward", type=float, default=0.05, help="forward noise, fraction of the baseline")
    ap.add_argument("--yaw", type=float, default=0.3, help="yaw noise per edge, degrees")
    ap.add_argument("--outliers", type=float, default=0.02, help="fraction of gross outliers")
    ap.add_argument("--set", action="append", default=[], help="graph override for every variant")
    args = ap.parse_args(argv)
    sim = visual_sim(args.forward, args.yaw, args.outliers)
    for path in args.sequences:
        drive = load_drive(path, args.stride)
        runs = []
        for seed in args.seeds:
            edges, _ = simulate_visual_edges(drive.gt, sim, np.random.default_rng(seed))
            runs.append(run_variants(drive, edges, args.set))
        res = {k: tuple(float(np.mean([r[k][m] for r in runs])) for m in range(3)) for k in runs[0]}
        print(f"\n{path}: {len(drive.stamps)} frames, {drive.length_m:.1f} m, seeds {args.seeds}, {args.set}\n")
        print("| variant | output | RTE % | RRE °/100 m | final drift m |")
        print("|---|---|---|---|---|")
        for (name, o), (rte, rre, drift) in res.items():
            print(f"| {name} | {o} | {rte:.2f} | {rre:.2f} | {drift:.2f} |")
        print()
        print("\n".join(verdict(res)))


if __name__ == "__main__":
    main()
