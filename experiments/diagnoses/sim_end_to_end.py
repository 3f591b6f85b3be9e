"""Where the wall time of `bevfg sim` goes: imports, prepare(), the frame loop, the rest.

Runs ``bevfg sim --config CONFIG --seed S --frames N --out OUT --name 00`` in this process
with the stage functions of ``bevfg.sim.sequence`` wrapped, and prints per stage the wall and
CPU seconds (this process's threads; the frame loop also its albedo helpers'), with the
1-minute load average before and after: compare the loop's CPU ms per frame with
``bench/bench_sim.py``'s "bevfg sim loop" row run at the same load.

Usage: .venv/bin/python -m experiments.diagnoses.sim_end_to_end OUT [--frames N] [--seed S]
"""

from __future__ import annotations

import argparse
import os
import time

T_START = time.perf_counter()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=9000)
    ap.add_argument("--config", default="configs/sim/default.yaml")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    stages: list[tuple[str, float, float, float]] = []  # (name, wall s, CPU s here, CPU s in helpers)
    t0, c0 = time.perf_counter(), time.process_time()
    from bevfg import cli
    from bevfg.sim import sequence

    stages.append(("imports (bevfg.cli, bevfg.sim)", time.perf_counter() - t0, time.process_time() - c0, 0.0))
    helpers = {}

    def wrap(name):
        fn = getattr(sequence, name)

        def timed(*a, **k):
            t, c = time.perf_counter(), time.process_time()
            h0 = a[0].renderer.helper_cpu_s if name == "write_frames" else 0.0
            out = fn(*a, **k)
            h = (a[0] if name == "write_frames" else out).renderer.helper_cpu_s - h0
            if name == "prepare":
                helpers["sim"] = out
            stages.append((name, time.perf_counter() - t, time.process_time() - c, h))
            return out

        setattr(sequence, name, timed)

    wrap("prepare")
    wrap("write_frames")
    t0, c0 = time.perf_counter(), time.process_time()
    argv = ["sim", "--config", args.config, "--seed", str(args.seed), "--frames", str(args.frames)]
    cli.main([*argv, "--out", args.out, "--name", "00", "--force"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    inner = sum(w for n, w, _, _ in stages if n in ("prepare", "write_frames"))
    inner_c = sum(c for n, _, c, _ in stages if n in ("prepare", "write_frames"))
    stages.append(("the rest (parse, sensors, files, rename)", wall - inner, cpu - inner_c, 0.0))
    total = time.perf_counter() - T_START
    start = [(w, c) for n, w, c, _ in stages if not n.startswith(("write_frames", "the rest"))]
    helper_all = helpers["sim"].renderer.helper_cpu_s  # boot, scene (where it built it) and albedo
    print(f"{args.frames} frames, seed {args.seed}; load avg {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    for name, w, c, h in stages:
        extra = f" + {h:.2f} s helpers (their boot; the scene where one built it)" if name == "prepare" else ""
        if name == "write_frames":
            per = (c + h) / args.frames * 1000
            extra = f" + {h:.2f} s helpers ({args.frames / w:.1f} frames/s, {per:.0f} CPU ms/frame)"
        print(f"  {name:<42} {w:7.2f} s wall {c:7.2f} s CPU{extra}")
    name = "start-up: imports + prepare (this process)"
    print(f"  {name:<42} {sum(w for w, _ in start):7.2f} s wall {sum(c for _, c in start):7.2f} s CPU")
    name = "CPU of all: this process + helpers"
    print(f"  {name:<42} {time.process_time() + helper_all:7.2f} s CPU ({helper_all:.2f} s in helpers)")
    name = "whole script (interpreter start not counted)"
    print(f"  {name:<42} {total:7.2f} s  -> {args.frames / total:.1f} frames/s end to end")


if __name__ == "__main__":
    main()
