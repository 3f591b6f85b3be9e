"""What a model's forward step error correlates with: least-squares fits on the body's motion.

    .venv/bin/python -m experiments.diagnoses.step_error_regressors runs/study/cpu_v3_level2/final.ckpt \
        --attitude true --out experiments/diagnoses/step_error_regressors.md

Steps 3 frames apart on the test worlds (``predict_steps``); the forward error of each step
(estimate minus ground truth, metres) is fit on the changes over the step of the body's height
(camera height: the lift assumes the nominal one), pitch and roll, and on the step length; R^2
is the share of the error's variance each fit explains.
"""

from __future__ import annotations

import argparse
import glob

import numpy as np
import torch

from bevfg.data import open_sequence
from bevfg.eval.steps import gt_steps
from bevfg.io import atomic_write_text
from network.checkpoint import model_from_checkpoint
from network.dataset import frame_attitude
from network.heldout import predict_steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--test", default="data/sim/sequences/3?")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--attitude", default="auto", help="what the frames are lifted at (predict_steps)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, _ = model_from_checkpoint(args.checkpoint)
    cols = []
    for path in sorted(glob.glob(args.test)):
        seq = open_sequence(path)
        frames, steps = predict_steps(model, seq, args.stride, attitude=args.attitude)
        T = gt_steps(seq.gt_se2, frames)
        z = np.asarray(seq.gt_poses)[frames, 2, 3]
        att = frame_attitude(seq, frames)
        cols.append(np.c_[steps[:, 0, 2] - T[:, 0, 2], np.diff(z), np.diff(att, axis=0), np.hypot(*T[:, :2, 2].T)])
    e, dz, dp, dr, length = np.concatenate(cols).T
    one = np.ones_like(e)
    fits = {
        "height change": np.c_[dz, one],
        "pitch change": np.c_[dp, one],
        "roll change": np.c_[dr, one],
        "step length": np.c_[length, one],
        "height, pitch and roll changes": np.c_[dz, dp, dr, one],
    }
    lines = [
        f"# Forward step error against the body's motion: {args.checkpoint}",
        "",
        "Command: `.venv/bin/python -m experiments.diagnoses.step_error_regressors "
        f"{args.checkpoint} --attitude {args.attitude}`; "
        f"{len(e)} steps of {args.test} at stride {args.stride}, lifted at attitude '{args.attitude}'. "
        f"Mean |forward error| {np.abs(e).mean():.3f} m, mean step {length.mean():.2f} m; std of the "
        f"height change {dz.std() * 100:.2f} cm, of the pitch change {np.degrees(dp.std()):.3f} deg.",
        "",
        "| regressors | coefficients (per m, rad, rad, m; then the intercept) | R^2 |",
        "|---|---|---|",
    ]
    for name, X in fits.items():
        b, *_ = np.linalg.lstsq(X, e, rcond=None)
        r2 = 1.0 - (e - X @ b).var() / e.var()
        lines.append(f"| {name} | {', '.join(f'{v:.3g}' for v in b)} | {r2:.3f} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
