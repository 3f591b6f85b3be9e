"""What moves the window between solves on the fast straight drive of tests/graph/test_online_fusion.py.

Per solve (one per frame) it records the newest gyro bias estimate, the wheel scale
estimate and the heading of the window's oldest and newest poses, and how much the
heading of the oldest pose (and the lateral position of the previous frame) moved since
the previous solve. Variants: the shipped ``wheel_gyro`` config, each with the other
smoother, the scale allowance instead of the scale state, no marginalisation
(``window`` = all frames), and the exact causal solve (Levenberg-Marquardt over every
factor up to frame k, no fixed-lag smoother at all)::

    .venv/bin/python -m experiments.diagnoses.online_zigzag
    .venv/bin/python -m experiments.diagnoses.online_zigzag --trace 20 --variants shipped
    .venv/bin/python -m experiments.diagnoses.online_zigzag --seeds 0 1 2 3 4 5

The drive, its edges and logs are those of the test (seed 0); ``--seeds`` prints instead,
per seed of the drive, the final position error and lateral RMS of the online output, chained
and of the estimates, and of the batch solve, with the gyro and without.
"""

from __future__ import annotations

import argparse

import numpy as np

from bevfg.geometry import se2, se2_relative, se2_xyt
from graph.config import load_graph_config
from graph.keys import SCALE_KEY, bias_key
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import VisualSimConfig, simulate_imu_log, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

SPEED, N = 25.0, 300

VARIANTS = {
    "shipped": [],
    "outputs=estimate": ["outputs=estimate"],
    "smoother=batch": ["smoother=batch"],
    "scale allowance": ["wheel.scale_model=allowance"],
    "window=all": [f"window={N}"],
    "exact causal": ["exact"],
    "gyro off": ["sensors.gyro=false"],
    "bias allowance": ["gyro.bias_model=allowance"],
}


def drive(seed: int = 0):
    """Straight drive at 25 m/s, 300 frames at 10 Hz: truth, stamps, edges, wheel and ideal-gyro logs."""
    stamps = np.arange(N) * 0.1
    gt = se2(SPEED * stamps, np.zeros(N), np.zeros(N))
    rng = np.random.default_rng(seed)
    sim = VisualSimConfig(base=(0.05, 0.02, 0.003), per_metre=(0.02, 0.01, 0.001))
    edges, _ = simulate_visual_edges(gt, sim, rng)
    wheel = simulate_wheel_log(stamps, gt, rng, 100.0, 0.0, 0.02, 0.002, 0.05)
    imu = simulate_imu_log(stamps, gt, rng, 100.0, 0.0, 0.0)
    return gt, stamps, edges, wheel, imu


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _solve_state(s: SlidingWindowSmoother, k: int, exact: bool) -> dict:
    """Bias, scale and window headings after the solve of frame k."""
    w = s._window
    if exact:
        vals = w.batch_values()
        P = s.batch().poses
        ids = list(w.ids)
        oldest = ids[max(0, len(ids) - s.cfg.window)]
        return {
            "bias": vals.atDouble(bias_key(k)) if vals.exists(bias_key(k)) else np.nan,
            "scale": vals.atDouble(SCALE_KEY) if vals.exists(SCALE_KEY) else np.nan,
            "oldest": oldest,
            "th_old": se2_xyt(P[w.seq[oldest]])[2],
            "th_new": se2_xyt(P[w.seq[k]])[2],
            "poses": {f: np.asarray(P[w.seq[f]]) for f in {oldest, ids[min(w.seq[oldest] + 1, k)], *ids[-2:]}},
        }
    fls = w._fls
    ids = s.window_ids()
    vals = fls.calculateEstimate()
    return {
        "bias": vals.atDouble(bias_key(k)) if vals.exists(bias_key(k)) else np.nan,
        "scale": vals.atDouble(SCALE_KEY) if vals.exists(SCALE_KEY) else np.nan,
        "oldest": ids[0],
        "th_old": se2_xyt(w.estimate(ids[0]))[2],
        "th_new": se2_xyt(w.estimate(k))[2],
        "poses": {f: w.estimate(f) for f in {*ids[:2], *ids[-2:]}},
    }


def run(overrides: list[str], trace: int | None = None, seed: int = 0) -> dict:
    """Fuse the drive with ``wheel_gyro`` + ``overrides``; the figures of the window's moves."""
    exact = "exact" in overrides
    cfg = load_graph_config("wheel_gyro", [o for o in overrides if o != "exact"])
    gt, stamps, edges, wheel, imu = drive(seed)
    s = SlidingWindowSmoother(cfg, log_warnings=False)
    states, online = [], []
    for k in range(N):
        w = g = None
        if k:
            w = integrate_wheel(wheel, stamps[k - 1], stamps[k], cfg)
            g = integrate_gyro(imu, stamps[k - 1], stamps[k], cfg)
        s.add_frame(k, stamps[k], edges[k], w, g)
        st = _solve_state(s, k, exact)
        online.append(st["poses"][k])
        states.append(st)
        if trace is not None and k % max(trace, 1) == 0 and trace > 0:
            print(
                f"k={k:3d} bias={st['bias']:+.6f} scale={st['scale']:+.5f} oldest={st['oldest']:3d} "
                f"th_old={np.degrees(st['th_old']):+.3f}deg th_new={np.degrees(st['th_new']):+.3f}deg"
            )
    P = np.array(online)
    lat = se2_relative(P[:-1], P[1:])[:, 1, 2]
    # Moves between the solves of frames k - 1 and k: the previous frame's lateral position
    # and the heading of the oldest pose of solve k (in its frame), both seen in each solve.
    prev_move = [se2_relative(states[k - 1]["poses"][k - 1], states[k]["poses"][k - 1])[1, 2] for k in range(1, N)]
    old_turn = []
    for k in range(1, N):
        o = states[k]["oldest"]
        if o in states[k - 1]["poses"]:
            old_turn.append(se2_xyt(states[k]["poses"][o])[2] - se2_xyt(states[k - 1]["poses"][o])[2])
    bias = np.array([st["bias"] for st in states])
    out = {
        "estimate_lat": _rms(lat),
        "prev_move_lat": _rms(prev_move),
        "oldest_turn_deg": float(np.degrees(_rms(old_turn))),
        "db_rms": _rms(np.diff(bias[1:])) if np.isfinite(bias[1:]).all() else np.nan,
        "bias_end": bias[-1],
        "scale_end": states[-1]["scale"],
        "estimate_final": float(np.hypot(*(P[-1, :2, 2] - gt[-1, :2, 2]))),
        "head_end_deg": float(np.degrees(se2_xyt(P[-1])[2])),
    }
    for name in ("online", "smoothed"):
        Q = getattr(s, name)().poses
        out[f"{name}_lat"] = np.nan if exact else _rms(se2_relative(Q[:-1], Q[1:])[:, 1, 2])
        out[f"{name}_final"] = np.nan if exact else float(np.hypot(*(Q[-1, :2, 2] - gt[-1, :2, 2])))
    return out


def seed_sweep(seeds: list[int]) -> None:
    """Final error (m) and lateral RMS (m) per seed: chained vs estimate outputs, gyro on and off."""
    print("| seed | online final m: chained / estimate / gyro off | batch final m: gyro / gyro off | ", end="")
    print("online lat RMS m: chained / estimate |")
    print("|---|---|---|---|")
    for seed in seeds:
        gt, stamps, edges, wheel, imu = drive(seed)
        res = {}
        for name, ov in (("chained", []), ("estimate", ["outputs=estimate"]), ("off", ["sensors.gyro=false"])):
            cfg = load_graph_config("wheel_gyro", ov)
            s = SlidingWindowSmoother(cfg, log_warnings=False)
            for k in range(N):
                w = integrate_wheel(wheel, stamps[k - 1], stamps[k], cfg) if k else None
                g = integrate_gyro(imu, stamps[k - 1], stamps[k], cfg) if k else None
                s.add_frame(k, stamps[k], edges[k], w, g)
            on, ba = s.online().poses, s.batch().poses
            res[name] = [float(np.hypot(*(P[-1, :2, 2] - gt[-1, :2, 2]))) for P in (on, ba)]
            res[name].append(_rms(se2_relative(on[:-1], on[1:])[:, 1, 2]))
        c, e, o = res["chained"], res["estimate"], res["off"]
        print(f"| {seed} | {c[0]:.1f} / {e[0]:.1f} / {o[0]:.1f} | {c[1]:.1f} / {o[1]:.1f} | {c[2]:.3f} / {e[2]:.3f} |")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--trace", type=int, default=None, help="print every N-th solve (0: none)")
    ap.add_argument("--set", nargs="*", default=[], help="extra overrides for every variant")
    ap.add_argument("--seeds", type=int, nargs="*", default=None, help="the per-seed table instead")
    args = ap.parse_args(argv)
    if args.seeds:
        seed_sweep(args.seeds)
        return
    cols = ["variant", "X(k) as added: lat RMS m", "prev pose moved RMS m", "oldest pose turned RMS deg"]
    cols += ["db RMS rad/s", "final bias rad/s", "final scale", "X(k) final m", "final heading deg"]
    cols += ["online lat RMS m", "fixed-lag lat RMS m", "online final m", "fixed-lag final m"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for name in args.variants:
        r = run(VARIANTS[name] + args.set, args.trace)
        print(
            f"| {name} | {r['estimate_lat']:.3f} | {r['prev_move_lat']:.3f} | {r['oldest_turn_deg']:.3f} | "
            f"{r['db_rms']:.2e} | {r['bias_end']:+.2e} | {r['scale_end']:+.4f} | {r['estimate_final']:.1f} | "
            f"{r['head_end_deg']:+.2f} | {r['online_lat']:.3f} | {r['smoothed_lat']:.3f} | "
            f"{r['online_final']:.1f} | {r['smoothed_final']:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
