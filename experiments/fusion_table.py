"""The fusion table of docs/graph.md: one run's edges re-fused with each sensor, via ``bevfg fuse``.

For a run directory of ``bevfg run`` on a simulator sequence (its edges.csv and gt.tum) and the
sequence's own logs, prints RTE (%), RRE (°/100 m) and the final position drift (m) of the
online and batch outputs for: dead reckoning (wheel v + omega; speed + gyro), the visual raw
chain and graph, and the graph with each sensor added::

    .venv/bin/python -m experiments.fusion_table --run runs/seq90 --sequence data/sim/sequences/90 --out /tmp/ft
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bevfg.data import open_sequence
from bevfg.geometry import se2_inverse
from bevfg.io import write_wheel_csv
from bevfg.pipeline.fuse import FuseOptions, fuse
from bevfg.types import WheelLog

#: (row name, graph config, wheel log: "auto" | "speed" | "", imu, extra overrides, outputs)
VARIANTS = [
    ("dead reckoning: wheel v + omega", "wheel", "auto", "", ("sensors.visual=false",), ("batch",)),
    ("dead reckoning: speed + gyro", "wheel_gyro", "speed", "auto", ("sensors.visual=false",), ("batch",)),
    ("visual raw chain", "default", "", "", (), ("raw",)),
    ("visual graph", "default", "", "", (), ("online", "batch")),
    ("visual + wheel", "wheel", "auto", "", (), ("online", "batch")),
    ("visual + gyro", "wheel_gyro", "", "auto", (), ("online", "batch")),
    ("visual + wheel + gyro", "wheel_gyro", "auto", "auto", (), ("online", "batch")),
    (
        "visual + wheel + gyro, bias state",
        "wheel_gyro",
        "auto",
        "auto",
        ("gyro.bias_model=state",),
        ("online", "batch"),
    ),
    ("visual + speed + gyro", "wheel_gyro", "speed", "auto", (), ("online", "batch")),
]


def _final_drift(tr, gt) -> float:
    """Final position error (m), both trajectories expressed from their first pose, matched by stamp."""
    idx = np.searchsorted(gt.stamps, tr.stamps[-1])
    e = se2_inverse(tr.poses[0]) @ tr.poses[-1]
    g = se2_inverse(gt.poses[0]) @ gt.poses[min(idx, len(gt) - 1)]
    return float(np.hypot(*(e[:2, 2] - g[:2, 2])))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--sequence", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seq = open_sequence(args.sequence)
    speed = write_wheel_csv(out / "speed.csv", WheelLog(seq.wheel.t, seq.wheel.v, None))
    gt = seq.gt_trajectory(se2=True)
    print("| variant | output | RTE % | RRE °/100 m | final drift m |")
    print("|---|---|---|---|---|")
    for n, (name, graph, wheel, imu, sets, outputs) in enumerate(VARIANTS):
        opts = FuseOptions(
            run_dir=args.run,
            sequence=args.sequence,
            wheel=str(speed) if wheel == "speed" else wheel,
            imu=imu,
            graph=graph,
            graph_overrides=sets,
            plots=False,
        )
        res = fuse(out / f"v{n}", opts)
        for o in outputs:
            m = res.metrics[o]["row"]
            drift = _final_drift(res.trajectories[o], gt)
            print(f"| {name} | {o} | {m['rte_pct']:.2f} | {m['rre_deg_per_100m']:.2f} | {drift:.2f} |")


if __name__ == "__main__":
    main()
