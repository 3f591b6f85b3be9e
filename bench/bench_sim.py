"""Rendering speed of the simulator (bevfg.sim) at 640x192, measured side by side in one run.

Prints frames per second for, on the same frames of one world:

- ray casting only (Open3D ``RaycastingScene.cast_rays``, one ray per pixel, + moving cars);
- a full frame (cast + procedural shading + tone curve + noise) with one thread and with all;
- a full frame plus RGB->BGR and PNG encoding, one after the other;
- what ``bevfg sim`` does per frame (``bevfg.sim.sequence.write_frames``: render, then PNG
  encoding and fsynced atomic writes in a writer thread, overlapped with the next frame);

with the wall-clock rate, the CPU time per frame (summed over this process's threads and the
renderer's albedo helper processes, so roughly independent of other load on a shared machine)
and the 1-minute load average before and after. Compare the rows with each other rather than
with runs made at other times. The target is 20 frames/s at 640x192 for the full frame.

It renders with sun cast shadows and every camera effect (``effects.enabled=true``; motion blur
from the shutter pose of each frame included); trailing ``key=value`` overrides change it, e.g.
``render.shadows=false effects.enabled=false`` for the plain look.

Usage: .venv/bin/python bench/bench_sim.py [--frames N] [--width W --height H] [--seed S] [--threads T] [key=value ...]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bevfg.sim import load_sim_config, prepare
from bevfg.sim.sequence import shutter_pose, write_frames

TARGET_FPS = 20.0


def _cpu_s(renderer) -> float:
    """CPU seconds of this process (all threads) and of the renderer's helper processes."""
    return time.process_time() + renderer.helper_cpu_s


def _fps(fn, frames: range, renderer) -> tuple[float, float]:
    """(wall-clock frames/s, CPU ms per frame)."""
    t0, c0 = time.perf_counter(), _cpu_s(renderer)
    for f in frames:
        fn(f)
    return len(frames) / (time.perf_counter() - t0), (_cpu_s(renderer) - c0) / len(frames) * 1000


def look_costs(sim, frames: range, T_open: list) -> list[tuple[str, float, float]]:
    """(variant, CPU ms, wall ms) per frame, one thread, of the plain look, + shadows, + shadows and
    camera effects, and the + effects colour frame grey: renderers of the same world, the variants
    interleaved frame by frame (so drifting load on a shared machine hits them alike)."""
    import dataclasses

    from bevfg.sim.render import Renderer

    r0 = sim.renderer
    variants = {
        "plain (no shadows, no effects)": (False, None, False),
        "+ shadows": (True, None, False),
        "+ shadows + effects": (True, r0.effects, False),
        "+ shadows + effects, grey": (True, r0.effects, True),
    }
    rs = {
        k: Renderer(sim.world, sim.camera, dataclasses.replace(r0.cfg, shadows=sh), r0.look, 1, effects=fx, grey=g)
        for k, (sh, fx, g) in variants.items()
    }
    cpu = dict.fromkeys(rs, 0.0)
    wall = dict.fromkeys(rs, 0.0)
    rng = np.random.default_rng(0)
    for f in frames:
        for k, r in rs.items():
            c0, t0 = time.process_time(), time.perf_counter()
            r.render(sim.T_Wc[f], f / 10, rng, T_open[f])
            cpu[k] += time.process_time() - c0
            wall[k] += time.perf_counter() - t0
    for r in rs.values():
        r.close()
    return [(k, cpu[k] / len(frames) * 1000, wall[k] / len(frames) * 1000) for k in rs]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--seed", type=int, default=9100)
    ap.add_argument("--threads", type=int, default=0, help="threads of the 'all threads' rows (0 = one per core)")
    ap.add_argument(
        "--look-costs", action="store_true", help="only the cost of shadows and effects (1 thread, interleaved)"
    )
    ap.add_argument("overrides", nargs="*", metavar="key=value", help="SimConfig overrides")
    args = ap.parse_args()
    n = args.frames
    size = [f"camera.width={args.width}", f"camera.height={args.height}"]
    cfg = load_sim_config(None, [f"frames={n + 5}", *size, "effects.enabled=true", *args.overrides])
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    sim = prepare(cfg, args.seed, nthreads=args.threads)
    t_prep = time.perf_counter() - t0
    r = sim.renderer
    rng = np.random.default_rng(0)
    shutter = r.effects.shutter_s
    T_open = [shutter_pose(sim, f, shutter, cfg.sensors.rate_hz) if shutter > 0 else None for f in range(n + 5)]
    for f in range(3):  # warm-up (also starts the renderer's helper processes)
        r.render(sim.T_Wc[f], f / 10, rng, T_open[f])
    frames = range(3, 3 + n)
    if args.look_costs:
        rows = look_costs(sim, frames, T_open)
        tris = len(sim.world.triangles)
        print(f"look costs, {args.width}x{args.height}, seed {args.seed}, {n} frames, {tris} triangles,")
        print(f"one thread, interleaved; load avg {load0:.1f} -> {os.getloadavg()[0]:.1f}")
        for name, cpu_ms, wall_ms in rows:
            print(f"  {name:<32} {cpu_ms:7.1f} CPU ms/frame  {wall_ms:7.1f} ms/frame wall")
        r.close()
        return

    def cast(f):
        r.cast(sim.T_Wc[f], r.dirs_cam, f / 10)

    def full(f):
        r.render(sim.T_Wc[f], f / 10, rng, T_open[f])

    def full_png(f):
        img, _ = r.render(sim.T_Wc[f], f / 10, rng, T_open[f])
        cv2.imencode(".png", img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR))

    def sim_loop(tmp: Path) -> tuple[float, float]:
        (tmp / "image_2").mkdir()
        t0, c0 = time.perf_counter(), _cpu_s(r)
        write_frames(sim, cfg, args.seed, tmp, frames)
        return n / (time.perf_counter() - t0), (_cpu_s(r) - c0) / n * 1000

    rows = [("ray cast only", _fps(cast, frames, r))]
    r.nthreads = 1
    rows.append(("full frame, 1 thread", _fps(full, frames, r)))
    r.nthreads = args.threads
    rows.append(("full frame, all threads", _fps(full, frames, r)))
    rows.append(("full frame + PNG encode", _fps(full_png, frames, r)))
    with tempfile.TemporaryDirectory() as tmp:
        rows.append(("bevfg sim loop (PNG writer)", sim_loop(Path(tmp))))
    load1 = os.getloadavg()[0]
    look = " ".join(args.overrides) or "default config (shadows, effects)"
    print(f"bench_sim: {args.width}x{args.height}, seed {args.seed}, {n} frames, {len(sim.world.triangles)} triangles")
    print(f"config: {look}")
    print(f"world + route + scene build: {t_prep:.2f} s; cores: {os.cpu_count()}; load avg {load0:.1f} -> {load1:.1f}")
    print("  (CPU ms = CPU time per frame incl. helper processes: what the frame costs regardless of other load)")
    for name, (fps, cpu_ms) in rows:
        print(f"  {name:<28} {fps:7.1f} frames/s  {1000 / fps:7.1f} ms/frame wall  {cpu_ms:7.1f} CPU ms/frame")
    fps_full = rows[2][1][0]
    verdict = "met" if fps_full >= TARGET_FPS else "NOT met"
    print(f"target {TARGET_FPS:.0f} frames/s (full frame, all threads): {verdict} ({fps_full:.1f} frames/s)")


if __name__ == "__main__":
    main()
