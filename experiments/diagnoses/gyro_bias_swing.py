"""Why each frame's own estimate zigzags on a fast straight drive with a gyro bias state.

A straight drive at ``--speed`` m/s (10 Hz, ``--frames`` frames) with simulated visual edges of
realistic noise, wheel odometry and an ideal gyro, through ``configs/graph/wheel_gyro.yaml``
with each ``bias_model`` and with the gyro off, its outputs built of each frame's own
estimate (``outputs: estimate``; the shipped ``chained`` outputs do not zigzag:
``experiments/diagnoses/online_zigzag.py``). Prints the per-step lateral RMS of the online,
fixed-lag and batch outputs, the final position error, and how well the online output's lateral steps are
predicted by the change of the bias estimate times its lever arm ``v t^2 / 2`` (the lateral
shift of a pose ``t`` s after the start when the heading slope changes by ``db``)::

    .venv/bin/python -m experiments.diagnoses.gyro_bias_swing --speed 25 --frames 300
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bevfg.geometry import se2, se2_relative
from graph.config import BiasModel, load_graph_config
from graph.keys import bias_key
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import VisualSimConfig, simulate_imu_log, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def run(speed: float, frames: int, bias_model: BiasModel | None, window: int, seed: int) -> dict:
    """One drive through the shipped wheel_gyro config with ``bias_model`` (None: the gyro off)."""
    stamps = np.arange(frames) * 0.1
    gt = se2(speed * stamps, np.zeros(frames), np.zeros(frames))
    rng = np.random.default_rng(seed)
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(base=(0.05, 0.02, 0.003), per_metre=(0.02, 0.01, 0.001)), rng)
    wheel = simulate_wheel_log(stamps, gt, rng, 100.0, 0.0, 0.02, 0.002, 0.05)
    imu = simulate_imu_log(stamps, gt, rng, 100.0, 0.0, 0.0)
    base = load_graph_config("wheel_gyro", [f"window={window}", "outputs=estimate"])
    if bias_model is None:
        cfg = dataclasses.replace(base, sensors=dataclasses.replace(base.sensors, gyro=False))
    else:
        cfg = dataclasses.replace(base, gyro=dataclasses.replace(base.gyro, bias_model=bias_model))
    s = SlidingWindowSmoother(cfg, log_warnings=False)
    b_online = []
    for k in range(frames):
        w = g = None
        if k:
            w = integrate_wheel(wheel, stamps[k - 1], stamps[k], cfg)
            g = integrate_gyro(imu, stamps[k - 1], stamps[k], cfg)
        s.add_frame(k, stamps[k], edges[k], w, g)
        if k and bias_model is BiasModel.STATE:
            b_online.append(s._window._fls.calculateEstimateDouble(bias_key(k)))
    out = {}
    for name in ("online", "smoothed", "batch"):
        P = getattr(s, name)().poses
        out[name] = _rms(se2_relative(P[:-1], P[1:])[:, 1, 2])
        out[f"{name}_final_m"] = float(np.hypot(*(P[-1, :2, 2] - gt[-1, :2, 2])))
    if b_online:
        lat = se2_relative(s.online().poses[:-1], s.online().poses[1:])[:, 1, 2][1:]
        pred = -np.diff(b_online) * speed * stamps[2:] ** 2 / 2
        out["corr"] = float(np.corrcoef(pred, lat)[0, 1])
        out["final_bias"] = b_online[-1]
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=25.0)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cols = ["bias_model", "window", "online lat RMS m", "fixed-lag lat RMS m", "batch lat RMS m"]
    cols += ["online final m", "batch final m", "corr(lat, -db v t^2/2)"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|---|")
    variants = [(BiasModel.STATE, 20), (BiasModel.STATE, args.frames), (BiasModel.ALLOWANCE, 20), (BiasModel.NONE, 20)]
    variants.append((None, 20))
    for bm, window in variants:
        r = run(args.speed, args.frames, bm, window, args.seed)
        corr = f"{r['corr']:.3f}" if "corr" in r else "-"
        name = bm.value if bm else "gyro off"
        print(
            f"| {name} | {window} | {r['online']:.3f} | {r['smoothed']:.3f} | {r['batch']:.3f} | "
            f"{r['online_final_m']:.1f} | {r['batch_final_m']:.1f} | {corr} |"
        )


if __name__ == "__main__":
    main()
