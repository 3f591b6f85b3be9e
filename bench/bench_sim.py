"""Rendering speed of the simulator (bevfg.sim) at 640x192, measured side by side in one run.

Prints frames per second for, on the same frames of one world:

- ray casting only (Open3D ``RaycastingScene.cast_rays``, one ray per pixel, + moving cars);
- a full frame (cast + procedural shading + tone curve + noise), with all threads and with one;
- a full frame plus RGB->BGR and PNG encoding (what ``bevfg sim`` does per frame);

with the wall-clock rate, the process CPU time per frame (independent of other load on
a shared machine) and the 1-minute load average before and after. Compare the rows with
each other rather than with runs made at other times.

Usage: .venv/bin/python bench/bench_sim.py [--frames N] [--width W --height H] [--seed S]
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from bevfg.sim import load_sim_config, prepare


def _fps(fn, frames: range) -> tuple[float, float]:
    """(wall-clock frames/s, CPU ms per frame summed over this process's threads)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for f in frames:
        fn(f)
    return len(frames) / (time.perf_counter() - t0), (time.process_time() - c0) / len(frames) * 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--seed", type=int, default=9100)
    args = ap.parse_args()
    n = args.frames
    cfg = load_sim_config(None, [f"frames={n + 5}", f"camera.width={args.width}", f"camera.height={args.height}"])
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    sim = prepare(cfg, args.seed)
    t_prep = time.perf_counter() - t0
    r = sim.renderer
    rng = np.random.default_rng(0)
    for f in range(3):  # warm-up
        r.render(sim.T_Wc[f], f / 10, rng)
    frames = range(3, 3 + n)

    def cast(f):
        r.cast(sim.T_Wc[f], r.dirs_cam, f / 10)

    def full(f):
        r.render(sim.T_Wc[f], f / 10, rng)

    def full_png(f):
        rgb, _ = r.render(sim.T_Wc[f], f / 10, rng)
        cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    rows = [("ray cast only", _fps(cast, frames)), ("full frame", _fps(full, frames))]
    r.nthreads = 1
    rows.append(("full frame, 1 cast thread", _fps(full, frames)))
    r.nthreads = 0
    rows.append(("full frame + PNG encode", _fps(full_png, frames)))
    load1 = os.getloadavg()[0]
    print(f"bench_sim: {args.width}x{args.height}, seed {args.seed}, {n} frames, {len(sim.world.triangles)} triangles")
    print(f"world + route + scene build: {t_prep:.2f} s; cores: {os.cpu_count()}; load avg {load0:.1f} -> {load1:.1f}")
    print("  (CPU ms = process CPU time per frame: what the frame costs regardless of other load)")
    for name, (fps, cpu_ms) in rows:
        print(f"  {name:<28} {fps:7.1f} frames/s  {1000 / fps:7.1f} ms/frame wall  {cpu_ms:7.1f} CPU ms/frame")


if __name__ == "__main__":
    main()
