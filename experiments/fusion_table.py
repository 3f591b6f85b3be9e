"""The fusion tables of docs/graph.md: runs' edges re-fused with each sensor, via ``bevfg fuse``.

For each ``--drive RUN SEQUENCE`` (a run directory of ``bevfg run`` and the sequence it ran
on, whose own logs are the vehicle's), prints RTE (%; the devkit's 3-D figure on the camera
poses where the ground truth is 3-D, as ``bevfg run`` scores), RRE (°/100 m) and the final
position drift (m, both trajectories from their first pose) of the online and batch
outputs for: dead reckoning (wheel v + omega; speed + gyro), the visual raw chain and
graph, and the graph with each sensor added. A sequence whose wheel log is speed-only (a
KITTI raw drive: the OXTS forward and lateral velocity) has no v + omega rows; its "wheel"
is that speed log. Each drive's table ends with the fused outputs that are worse than the
visual graph's output of the same kind on RRE::

    .venv/bin/python -m experiments.fusion_table --out /tmp/ft \\
        --drive runs/seq90 data/sim/sequences/90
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
    ("visual + speed + gyro", "wheel_gyro", "speed", "auto", (), ("online", "batch")),
    (
        "visual + wheel + gyro, bias allowance",
        "wheel_gyro",
        "auto",
        "auto",
        ("gyro.bias_model=allowance",),
        ("online", "batch"),
    ),
]


def final_drift(tr, gt) -> float:
    """Final position error (m), both trajectories expressed from their first pose, matched by stamp."""
    i0 = min(int(np.searchsorted(gt.stamps, tr.stamps[0] - 1e-6)), len(gt) - 1)
    i1 = min(int(np.searchsorted(gt.stamps, tr.stamps[-1] - 1e-6)), len(gt) - 1)
    e = se2_inverse(tr.poses[0]) @ tr.poses[-1]
    g = se2_inverse(gt.poses[i0]) @ gt.poses[i1]
    return float(np.hypot(*(e[:2, 2] - g[:2, 2])))


def _rows_for(seq) -> list[tuple]:
    """The variants this sequence's logs allow (a speed-only wheel log: its speed is "wheel")."""
    rows = []
    for v in VARIANTS:
        name, graph, wheel, imu, sets, outputs = v
        if seq.wheel.omega is None:
            if name == "dead reckoning: wheel v + omega" or (wheel == "speed" and not name.startswith("dead")):
                continue
            wheel = "auto" if wheel == "speed" else wheel
        rows.append((name, graph, wheel, imu, sets, outputs))
    return rows


def drive_table(run: str, sequence: str, out: Path, overrides=(), only=()) -> tuple[list[str], dict]:
    """Markdown rows of one drive and {(variant, output): (RTE, RRE, drift)} (the variants in ``only``)."""
    seq = open_sequence(sequence)
    out.mkdir(parents=True, exist_ok=True)
    speed = write_wheel_csv(out / "speed.csv", WheelLog(seq.wheel.t, seq.wheel.v, None))
    gt = seq.gt_trajectory(se2=True)
    lines, res = [], {}
    for n, (name, graph, wheel, imu, sets, outputs) in enumerate(_rows_for(seq)):
        if only and name not in only:
            continue
        opts = FuseOptions(
            run_dir=run,
            sequence=sequence,
            wheel=str(speed) if wheel == "speed" else wheel,
            imu=imu,
            graph=graph,
            graph_overrides=(*sets, *overrides),
            plots=False,
        )
        r = fuse(out / f"v{n}", opts)
        for o in outputs:
            m = r.metrics[o]["row"]
            res[(name, o)] = (m["rte_pct"], m["rre_deg_per_100m"], final_drift(r.trajectories[o], gt))
            rte, rre, drift = res[(name, o)]
            lines.append(f"| {name} | {o} | {rte:.2f} | {rre:.2f} | {drift:.2f} |")
    return lines, res


def worse_heading(res: dict) -> list[str]:
    """Fused outputs whose RRE exceeds the visual graph's output of the same kind."""
    bad = []
    for (name, o), (_, rre, _) in res.items():
        vis = res.get(("visual graph", o))
        if vis and name.startswith("visual +") and "allowance" not in name and rre > vis[1] + 5e-3:
            bad.append(f"{name} ({o}): RRE {rre:.2f} > visual graph {vis[1]:.2f}")
    return bad


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", nargs=2, action="append", required=True, metavar=("RUN", "SEQUENCE"))
    ap.add_argument("--out", required=True)
    ap.add_argument("--set", action="append", default=[], help="graph override for every variant")
    ap.add_argument("--only", action="append", default=[], help="a variant (row name) to run; default all")
    args = ap.parse_args(argv)
    for d, (run, sequence) in enumerate(args.drive):
        lines, res = drive_table(run, sequence, Path(args.out) / f"d{d}", args.set, args.only)
        print(f"\n{sequence} (edges of {run})\n")
        print("| variant | output | RTE % | RRE °/100 m | final drift m |")
        print("|---|---|---|---|---|")
        print("\n".join(lines))
        bad = worse_heading(res)
        print("\nfused heading worse than the visual graph's: " + ("; ".join(bad) if bad else "none"), flush=True)


if __name__ == "__main__":
    main()
