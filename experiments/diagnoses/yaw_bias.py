"""Per-world heading bias of the levelled network and of the ground tracker, step by step.

    .venv/bin/python -m experiments.diagnoses.yaw_bias models/bevdwpvo-cpu-level/model.pt \
        'data/sim/sequences/[23]?' --y-half 6 1.5
    .venv/bin/python -m experiments.diagnoses.yaw_bias models/bevdwpvo-cpu-level/model.pt 'data/sim_kerb/sequences/6?'

Steps 3 frames apart; the network's (``predict_steps``, each frame lifted at the sequence's own
gyro attitude) and those of ``ipm-level`` warped at the same attitude, seeded with the
network's step (as ``bev-dwpvo-ground`` seeds it) and fitted over its whole reach, for each
lateral half-width of the fitted matches given (``--y-half``: ``IpmFrontEnd.fit_corridor``'
``whole_y_max``). For each world: the mean yaw error per step (estimate minus truth, degrees: the
bias that a chain integrates) and its RMS; for the tracker also the mean lateral error and the
share of steps it was ok and within 0.8 m of the network (the others are left out of its figures).
A chain drifts with the bias; the RMS is mostly each frame's own error, which telescopes along a
chain. experiments/forward_motion/NOTES.md §25.
"""

from __future__ import annotations

import argparse
import glob
import itertools

import numpy as np
import torch

from bevfg.data import open_sequence
from bevfg.eval.steps import gt_steps
from experiments.forward_motion.study import ground_codes
from network.checkpoint import model_from_checkpoint
from network.heldout import predict_steps


def yaw_deg(T: np.ndarray) -> np.ndarray:
    """Headings (N,) in degrees of SE(2) steps (N, 3, 3)."""
    return np.degrees(np.arctan2(T[:, 1, 0], T[:, 0, 0]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="a levelled model's checkpoint (network attitude: given)")
    ap.add_argument("sequences", help="glob of sequence directories with imu.csv and ground truth")
    ap.add_argument("--y-half", type=float, nargs="+", default=[6.0, 1.5], help="lateral half-widths, metres")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--gate", type=float, default=0.8)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, _ = model_from_checkpoint(args.checkpoint)
    cols = "| world | network bias ° | network RMS ° |" + "".join(
        f" tracker ±{w:g} m: bias ° | RMS ° | lateral bias m | used |" for w in args.y_half
    )
    print(cols)
    print("|---" * (3 + 4 * len(args.y_half)) + "|")
    for path in sorted(glob.glob(args.sequences)):
        seq = open_sequence(path)
        frames, steps = predict_steps(model, seq, args.stride, attitude="imu")
        T = gt_steps(seq.gt_se2, frames)
        e_net = yaw_deg(steps) - yaw_deg(T)
        cells = [seq.name, f"{e_net.mean():+.3f}", f"{np.sqrt(np.mean(e_net**2)):.3f}"]
        fe, codes = ground_codes(seq, frames)
        for w in args.y_half:
            fits = [fe.fit_corridor(ci, cj, fe.correspondences(ci, cj, prior=steps[n]), y_half_m=w)
                    for n, (ci, cj) in enumerate(itertools.pairwise(codes))]  # fmt: skip
            G = np.array([f.T_ij for f in fits])
            used = np.array(
                [
                    f.ok and np.linalg.norm(f.T_ij[:2, 2] - s[:2, 2]) < args.gate
                    for f, s in zip(fits, steps, strict=True)
                ]
            )
            e = (yaw_deg(G) - yaw_deg(T))[used]
            lat = (G[:, 1, 2] - T[:, 1, 2])[used]
            cells += [f"{e.mean():+.3f}", f"{np.sqrt(np.mean(e**2)):.3f}", f"{lat.mean():+.3f}", f"{used.mean():.2f}"]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
