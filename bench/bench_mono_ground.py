"""Front-end throughput at KITTI resolution: mono-ground side by side with other front ends or its older code.

    .venv/bin/python bench/bench_mono_ground.py --sequence ../shared/data/kitti06_snippet [--frames 30]
        [--compare ipm classic] [--baseline SRC_DIR] [--stages] [--k 3] [--threads 2]

Each front end encodes every frame once and matches it with its K previous frames (the
default graph's k-1, k-2, k-3), most recent first, as ``bevfg run`` does; the graph and file
writing are left out. Images are read into memory first. The front ends run alternately twice
(A B A B) so load changes hit all of them; the table gives, per front end, frames/s (wall clock)
and CPU milliseconds per frame (the process's CPU time, all threads) of its faster round, and
the frames/s ratio to mono-ground. ``--threads`` sets OpenCV's thread count (the cores the front
end may use).

``--stages`` prints instead the CPU milliseconds per frame of mono-ground's stages (one round:
the per-frame tracking, the road fits, the re-tracking, the essential matrix, encode, the
covariance propagation), timing them by wrapping the functions.

``--baseline SRC_DIR`` adds mono-ground as the source tree SRC_DIR has it (an older commit, e.g.
``git worktree add /tmp/mono_old COMMIT``), run in a subprocess with SRC_DIR first on the path,
alternating with this tree's: the row ``mono-ground (SRC_DIR)``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import cv2


def frames_per_s(name: str, camera, images: list, stamps, k: int) -> tuple[float, float]:
    """(frames/s, CPU ms per frame) of encode + up to ``k`` matches per frame over ``images``."""
    from bevfg.frontends import make_frontend

    fe = make_frontend(name, camera=camera)
    window: list = []
    t0, c0 = time.perf_counter(), time.process_time()
    for n, (image, t) in enumerate(zip(images, stamps, strict=True)):
        code = fe.encode(image, n, float(t))
        for prev in reversed(window[-k:]):
            fe.match(prev, code)
        window.append(code)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return len(images) / wall, 1000.0 * cpu / len(images)


def stages(camera, images: list, stamps, k: int) -> None:
    """Print mono-ground's CPU ms per frame by stage (wrapped functions; a stage's time includes those it calls)."""
    import collections

    import bevfg.frontends.mono_ground as mg

    spent: collections.Counter = collections.Counter()

    def timed(owner, name: str, label: str) -> None:
        f = getattr(owner, name)

        def wrapper(*a, **kw):
            c = time.process_time()
            try:
                return f(*a, **kw)
            finally:
                spent[label] += time.process_time() - c

        setattr(owner, name, wrapper)

    F = mg.MonoGroundFrontEnd
    for owner, name, label in (
        (F, "encode", "encode (GFTT)"),
        (F, "_track_on", "per-frame KLT pass"),
        (F, "_road_fit", "road fits"),
        (F, "_retracked_fit", "road re-tracking + its fit"),
        (mg, "essential_motion", "essential matrix"),
        (mg, "body_covariance", "SE(2) covariance"),
        (F, "match", "match (all but encode)"),
    ):
        timed(owner, name, label)
    c0 = time.process_time()
    frames_per_s("mono-ground", camera, images, stamps, k)
    total = time.process_time() - c0
    print(f"mono-ground stages, CPU ms per frame over {len(images)} frames (total {1000 * total / len(images):.0f}):")
    for label, v in spent.most_common():
        print(f"  {label} | {1000 * v / len(images):.0f}")


def _load(sequence: str, frames: int):
    from bevfg.data import open_sequence

    seq = open_sequence(sequence)
    n = min(frames, len(seq))
    return seq, n, [seq.image(k) for k in range(n)]


def _baseline_round(src: str, args) -> tuple[float, float]:
    """One round of mono-ground from the source tree ``src``, in a subprocess."""
    cmd = [sys.executable, os.path.abspath(__file__), "--sequence", args.sequence, "--frames", str(args.frames)]
    cmd += ["--k", str(args.k), "--threads", str(args.threads), "--one-round"]
    env = {**os.environ, "PYTHONPATH": os.path.abspath(src)}
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    return r["fps"], r["cpu_ms"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", required=True)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--compare", nargs="*", default=["ipm", "classic"])
    ap.add_argument("--baseline", default=None, help="source tree of an older mono-ground (see the module doc)")
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--stages", action="store_true", help="mono-ground's CPU time by stage instead")
    ap.add_argument("--one-round", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    seq, n, images = _load(args.sequence, args.frames)
    if args.stages:
        stages(seq.camera, images, seq.stamps[:n], args.k)
        return
    if args.one_round:  # the baseline's subprocess: one round of mono-ground, as JSON
        fps, cpu = frames_per_s("mono-ground", seq.camera, images, seq.stamps[:n], args.k)
        print(json.dumps({"fps": fps, "cpu_ms": cpu}))
        return
    names = ["mono-ground", *args.compare]
    base = f"mono-ground ({args.baseline})" if args.baseline else None
    best = {name: (0.0, float("inf")) for name in names + ([base] if base else [])}
    for _ in range(2):
        for name in best:
            r = (
                _baseline_round(args.baseline, args)
                if name == base
                else frames_per_s(name, seq.camera, images, seq.stamps[:n], args.k)
            )
            best[name] = (max(best[name][0], r[0]), min(best[name][1], r[1]))
    c = seq.camera
    print(f"{n} frames of {c.width}x{c.height}, K={args.k} matches per frame, OpenCV threads {args.threads}")
    print("front end | frames/s | CPU ms per frame | frames/s ratio to mono-ground")
    for name, (fps, cpu) in best.items():
        print(f"{name} | {fps:.2f} | {cpu:.0f} | {fps / best['mono-ground'][0]:.2f}")


if __name__ == "__main__":
    main()
