"""Training-free front ends on a KITTI raw drive with either body frame of the reader.

``body="camera"`` mounts camera 0 level (as the odometry reader does); ``body="imu"`` takes
the camera's tilt from the calibration, in the OXTS unit's axes. ``--roll`` instead rolls the
level camera about the body's x axis by each angle given (degrees, positive: left side up), to
see how much of a heading drift a camera-to-road roll explains. Prints the heading change and
path length of the raw chain against the ground truth's.

    .venv/bin/python -m experiments.kitti_raw.body_frame DRIVE_DIR OUT [FRONTEND ...]
    .venv/bin/python -m experiments.kitti_raw.body_frame DRIVE_DIR OUT ipm --roll -1 1
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

import bevfg.data
from bevfg.data.kitti_raw import open_kitti_raw
from bevfg.geometry import euler_zyx, path_length, se3
from bevfg.pipeline.run import RunOptions, run_sequence


def _summary(traj) -> tuple[float, float]:
    T = traj.poses
    return float(np.rad2deg(np.arctan2(T[-1, 1, 0], T[-1, 0, 0]))), float(path_length(T)[-1])


def _rolled(drive: str, roll_deg: float):
    seq = open_kitti_raw(drive)
    R = se3(euler_zyx(np.deg2rad(roll_deg), 0.0, 0.0), np.zeros(3))
    seq.camera = replace(seq.camera, T_body_cam=R @ seq.camera.T_body_cam)
    return seq


def main(drive: str, out: str, frontends: list[str], rolls: list[float]) -> None:
    variants = {f"roll{r:+g}": (lambda d, _r=r: _rolled(d, _r)) for r in rolls} or {
        f"body={b}": (lambda d, _b=b: open_kitti_raw(d, body=_b)) for b in ("camera", "imu")
    }
    for body, opener in variants.items():
        bevfg.data.open_sequence = opener  # what run_sequence opens the drive with
        for fe in frontends:
            res = run_sequence(drive, Path(out) / f"{fe}_{body}", RunOptions(frontend=fe, plots=False), progress=False)
            seq = opener(drive)
            gt_yaw, gt_len = _summary(seq.gt_trajectory())
            yaw, length = _summary(res.trajectories["raw"])
            row = res.metrics["raw"]["row"]
            print(
                f"{fe:10s} {body:12s} heading {yaw:+7.2f} deg (GT {gt_yaw:+.2f}), path {length:6.1f} m "
                f"(GT {gt_len:.1f}), RTE {row['rte_pct']:.2f} %, RRE {row['rre_deg_per_100m']:.2f} deg/100m",
                flush=True,
            )


if __name__ == "__main__":
    args = sys.argv[3:]
    rolls = [float(a) for a in args[args.index("--roll") + 1 :]] if "--roll" in args else []
    names = args[: args.index("--roll")] if "--roll" in args else args
    main(sys.argv[1], sys.argv[2], names or ["ipm"], rolls)
