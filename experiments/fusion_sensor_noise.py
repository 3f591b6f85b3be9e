"""The wheel and gyro logs of drives against their ground truth: the figures behind the noise models.

For each sequence (a simulator world, a KITTI raw drive: its OXTS yaw rate and forward
speed), frame interval by frame interval (``--stride`` frames; 1 for a log sampled at the
frame times), integrates the logs with :mod:`graph.measurements` and compares with the
ground truth's SE(2) steps. Prints the gyro's mean bias (rad/s) and its white part as a
noise density (rad/s/sqrt(Hz), from the per-interval residual after the bias), and the
wheel's mean yaw error per metre (the left/right asymmetry), its white yaw part
(rad/sqrt(m)), its scale error and white forward part (m/sqrt(m)) and its lateral part::

    .venv/bin/python -m experiments.fusion_sensor_noise data/sim/sequences/90
"""

from __future__ import annotations

import argparse

import numpy as np

from bevfg.data import open_sequence
from bevfg.geometry import se2_inverse, se2_log, se2_relative
from graph.config import load_graph_config
from graph.measurements import integrate_gyro, integrate_wheel


def _white(err: np.ndarray, per: np.ndarray) -> tuple[float, float]:
    """(rate, std of the rest / sqrt(mean per)): the mean rate of ``err`` per unit of ``per`` and its white part."""
    rate = float(err.sum() / per.sum())
    return rate, float((err - rate * per).std() / np.sqrt(per.mean()))


def sensor_errors(path: str, stride: int) -> dict[str, float]:
    """The figures of the module docstring for one sequence."""
    seq = open_sequence(path)
    gt = seq.gt_trajectory(se2=True)
    cfg = load_graph_config("wheel_gyro", ["gyro.bias_model=none"])
    st, P = np.asarray(gt.stamps), gt.poses
    a, b = np.arange(0, len(st) - stride, stride), np.arange(stride, len(st), stride)
    truth = se2_log(se2_relative(P[a], P[b]))
    dt = st[b] - st[a]
    gyro = np.array([integrate_gyro(seq.imu, st[i], st[j], cfg).dtheta for i, j in zip(a, b, strict=True)])
    out = dict(zip(("gyro_bias", "gyro_density"), _white(gyro - truth[:, 2], dt), strict=True))
    incs = [integrate_wheel(seq.wheel, st[i], st[j], cfg, seq.imu) for i, j in zip(a, b, strict=True)]
    err = np.array(
        [se2_log(se2_inverse(se2_relative(P[i], P[j])) @ w.T_ij) for i, j, w in zip(a, b, incs, strict=True)]
    )
    dist = np.array([w.distance for w in incs])
    if seq.wheel.omega is not None:
        out["wheel_yaw_per_m"], out["wheel_yaw_white"] = _white(err[:, 2], dist)
    out["wheel_scale"], out["wheel_along_white"] = _white(err[:, 0], dist)
    out["wheel_lateral"] = float(err[:, 1].std() / np.sqrt(dist.mean()))
    out["frames"], out["dt"] = len(a) + 1, float(dt.mean())
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--stride", type=int, default=0, help="frames per interval (0: 3 for a 100 Hz log, else 1)")
    args = ap.parse_args(argv)
    cols = ["gyro_bias", "gyro_density", "wheel_yaw_per_m", "wheel_yaw_white", "wheel_scale", "wheel_along_white"]
    cols.append("wheel_lateral")
    print("| sequence | intervals s | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for path in args.sequences:
        seq = open_sequence(path)
        stride = args.stride or (3 if len(seq.imu.t) > 5 * len(seq.stamps) else 1)
        r = sensor_errors(path, stride)
        vals = " | ".join(f"{r[c]:.2e}" if c in r else "-" for c in cols)
        print(f"| {path} | {r['dt']:.2f} | {vals} |", flush=True)


if __name__ == "__main__":
    main()
