"""The devkit-3-D error floor of a perfect planar estimate on KITTI odometry ground truth.

A planar (SE(2)) method that is exact in the ground plane still scores RTE/RRE > 0 against
the 3-D ground truth: the climbs, pitch and roll it cannot represent. This prints, per
sequence, the devkit's figures on camera-0 poses (as published tables score), the same on
body poses (the camera 1.65 m higher up changes the translation errors a little), and the
planar figures (0 by construction).

Usage: .venv/bin/python -m experiments.planar_floor_kitti [SEQ ...]  (default 00 02 09)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from bevfg.eval import evaluate
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, se3_to_se2
from bevfg.io import read_kitti_poses
from bevfg.types import Trajectory

GT_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_gt"


def main(seqs: list[str]) -> None:
    print("seq   poses  path km  RTE % (cam)  RRE °/100m (cam)  RTE % (body)  RTE planar %")
    for s in seqs:
        T_wb = camera_to_body(read_kitti_poses(GT_DIR / f"{s}.txt"))
        gt = Trajectory(np.arange(len(T_wb)) * 0.1, T_wb)
        est = Trajectory(gt.stamps, se3_to_se2(T_wb))  # exact in the plane
        cam, body = evaluate(gt, est, T_body_cam=T_BODY_CAM_FORWARD), evaluate(gt, est)
        print(
            f"{s:4s}  {len(T_wb):5d}  {cam.gt_length_m / 1e3:7.2f}  {cam.rte:11.3f}  {cam.rre:16.3f}  "
            f"{body.rte:12.3f}  {cam.rte2d.rte_pct:12.2g}"
        )


if __name__ == "__main__":
    main(sys.argv[1:] or ["00", "02", "09"])
