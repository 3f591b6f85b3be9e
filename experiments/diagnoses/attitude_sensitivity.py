"""How accurate must the attitude be? Step error of a model lifted at perturbed attitudes.

Encodes the held-out test sequences (steps ``--stride`` frames apart, as the study does)
with every frame lifted at a chosen body pitch and roll, and prints the pooled step
errors (the study's definitions) for: the nominal mount (no attitude), the true attitude,
the true attitude plus independent Gaussian noise per frame (several sigmas), the true
attitude plus a common pitch offset, pitch and roll integrated from a simulated 3-axis gyro
(:mod:`bevfg.attitude`: body rates of the 100 Hz ground truth, ``gt_motion.csv``, plus the
simulator's gyro noise, initial bias and bias random walk on each axis, integrated with a
leak), and, for a model with an attitude head, the head's estimate (and its pitch alone,
roll zero). Noise is drawn with a fixed seed.

    .venv/bin/python -m experiments.diagnoses.attitude_sensitivity runs/study/cpu_v3_level/final.ckpt \\
        --out experiments/diagnoses/attitude_sensitivity.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from bevfg.data import open_sequence
from bevfg.eval.steps import gt_steps, step_errors
from experiments.forward_motion.study import pool_errors
from network.checkpoint import model_from_checkpoint
from network.dataset import frame_attitude, gyro_attitude, input_camera
from network.heldout import consecutive_steps, encode_frames


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="a training checkpoint or model.pt")
    ap.add_argument("--sequences", nargs="+", default=[f"data/sim/sequences/{s}" for s in (30, 31, 32, 33)])
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--sigmas-deg", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.3])
    ap.add_argument("--offset-deg", type=float, default=0.2, help="common pitch offset of every frame")
    ap.add_argument("--gyro-tau", type=float, nargs="+", default=[2.0], help="leak time constants of the gyro rows, s")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, help="also write the report here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, _ = model_from_checkpoint(args.model)
    model.eval()
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {}
    head_err, gyro_err = [], {}
    with torch.no_grad():
        for s in args.sequences:
            seq = open_sequence(s)
            model.set_camera(input_camera(seq.camera, model.cfg))
            frames = np.arange(0, len(seq), args.stride)
            true = frame_attitude(seq, frames)
            T_gt = gt_steps(seq.gt_se2, frames)
            cases = {"true pitch and roll": true, "true pitch, roll zero": true * np.array([1.0, 0.0])}
            cases = {"nominal mount (zero attitude)": np.zeros_like(true), **cases}
            for sig in args.sigmas_deg:
                cases[f"true + noise, sigma {sig:g} deg per frame"] = true + rng.normal(0, np.radians(sig), true.shape)
            offset = np.array([np.radians(args.offset_deg), 0.0])
            cases[f"true + common pitch offset {args.offset_deg:g} deg"] = true + offset
            for tau in args.gyro_tau:
                gyro = gyro_attitude(seq, frames, tau)
                cases[f"integrated gyro, leak {tau:g} s"] = gyro
                gyro_err.setdefault(tau, []).append(gyro - true)
            if model.cfg.attitude == "learned":
                head = encode_frames(model, seq, frames).attitude.numpy()
                head_err.append(head - true)
                cases["the head's estimate"] = head
                cases["the head's pitch, roll zero"] = head * np.array([1.0, 0.0])
            for name, att in cases.items():
                steps = consecutive_steps(model, encode_frames(model, seq, frames, att))
                rows.setdefault(name, []).append(step_errors(T_gt, steps))
    lines = [
        f"# Attitude sensitivity of {args.model}",
        "",
        f"Command: `.venv/bin/python -m experiments.diagnoses.attitude_sensitivity {' '.join(sys.argv[1:])}`",
        "",
        f"Test sequences {', '.join(args.sequences)}, steps {args.stride} frames apart; network attitude: "
        f"{model.cfg.attitude}.",
        "",
        "| lifted at | step t err % | step fwd err % | step yaw err deg |",
        "|---|---|---|---|",
    ]
    for name, errs in rows.items():
        p = pool_errors(errs)
        lines.append(f"| {name} | {p['trans_err_pct']:.1f} | {p['forward_err_pct']:.1f} | {p['yaw_err_deg']:.3f} |")
    for tau, errs in gyro_err.items():
        e = np.degrees(np.concatenate(errs))
        de = np.degrees(np.concatenate([np.diff(x[:, 0]) for x in errs]))
        lines += ["", f"Integrated gyro, leak {tau:g} s: mean abs pitch error {np.abs(e[:, 0]).mean():.3f} deg, "
                      f"roll {np.abs(e[:, 1]).mean():.3f} deg; error of the pitch change over a step: "
                      f"std {de.std():.3f} deg."]  # fmt: skip
    if head_err:
        e = np.degrees(np.concatenate(head_err))
        lines += ["", f"Attitude head error: mean abs pitch {np.abs(e[:, 0]).mean():.3f} deg, "
                      f"roll {np.abs(e[:, 1]).mean():.3f} deg."]  # fmt: skip
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
