"""How well a three-axis gyro log gives each frame's pitch: bias window x leak, no network.

    .venv/bin/python -m experiments.diagnoses.gyro_attitude_options data/sim/sequences/3? data/sim/sequences/90 \
        --out experiments/diagnoses/gyro_attitude.md

For each setting, the sequences' own ``imu.csv`` (three axes) is integrated as ``bevfg run``
does (:func:`bevfg.attitude.frame_attitude_from_imu`: the x/y rates less their mean over a
centred window, then pitch and roll with a leak) and compared with the ground-truth pitch at
every frame: the mean error per sequence (an offset common to a step's two frames scales the
lifted ground: 0.1 deg is about 1 % at 10 m), the rms error, and the error of the pitch change
over a step (stride frames), which moves one frame's ground against the other's.
"""

from __future__ import annotations

import argparse
import glob
import sys

import numpy as np

from bevfg.attitude import BIAS_WINDOW_S, LEAK_S, frame_attitude_from_imu
from bevfg.data import open_sequence
from bevfg.io import atomic_write_text
from network.dataset import frame_attitude


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", help="sequence directories or globs (three-axis imu.csv, ground truth)")
    ap.add_argument("--windows", type=float, nargs="+", default=[0, 10, 20, 40], help="bias windows, s (0: none)")
    ap.add_argument("--leaks", type=float, nargs="+", default=[1, 2, 5, 10, 0], help="leak time constants, s (0: none)")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    seqs = [open_sequence(p) for pat in args.sequences for p in sorted(glob.glob(pat))]
    names = [s.name for s in seqs]
    k = args.stride
    lines = [
        "# The gyro's pitch for the levelled lift: bias window x leak",
        "",
        "Made by `.venv/bin/python -m experiments.diagnoses.gyro_attitude_options "
        + " ".join(argv if argv is not None else sys.argv[1:])
        + "`",
        "(no network: the sequences' own three-axis `imu.csv` integrated as `bevfg run` does,",
        "`bevfg.attitude.frame_attitude_from_imu`, against the ground-truth pitch of every frame).",
        "",
        "An offset common to a step's two frames scales the lifted ground (0.1 deg is about 1 % at",
        "10 m, so it shows in RTE and D_scale, not in the step error); the change over a step moves",
        "one frame's ground against the other's (attitude_sensitivity.md: 0.05 deg per frame",
        "costs the levelled model 0.6 points of step error).",
        "",
        f"Sequences {', '.join(names)}; step = {k} frames. Errors in degrees, estimate minus ground truth.",
        "",
        f"| bias window s | leak s | mean pitch error per sequence ({', '.join(names)}) | rms pitch error | "
        "std of the step's pitch-change error |",
        "|---|---|---|---|---|",
    ]
    for window in args.windows:
        for leak in args.leaks:
            if window == 0 and leak == 0:
                continue  # plain integration of a biased gyro: drifts without bound
            means, rms, step = [], [], []
            for seq in seqs:
                frames = np.arange(len(seq))
                est = frame_attitude_from_imu(
                    seq.imu, seq.stamps, tau_s=leak or np.inf, bias_window_s=window or None, source=str(seq.root)
                )[:, 0]
                e = np.degrees(est - frame_attitude(seq, frames)[:, 0])
                means.append(e.mean())
                rms.append(np.sqrt((e**2).mean()))
                step.append(np.std(e[k:] - e[:-k]))
            mark = " **(bevfg run)**" if (window, leak) == (BIAS_WINDOW_S, LEAK_S) else ""
            lines.append(
                f"| {window:g}{mark} | {leak:g} | {' '.join(f'{m:+.3f}' for m in means)} | "
                f"{np.mean(rms):.3f} | {np.mean(step):.4f} |"
            )
    text = "\n".join(lines)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
