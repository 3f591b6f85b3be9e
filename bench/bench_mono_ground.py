"""Front-end throughput at KITTI resolution: mono-ground side by side with other front ends.

    .venv/bin/python bench/bench_mono_ground.py --sequence ../shared/data/kitti06_snippet [--frames 30]
        [--compare ipm classic] [--k 3] [--threads 2]

Each front end encodes every frame once and matches it with its K previous frames (the
default graph's k-1, k-2, k-3), as ``bevfg run`` does; the graph and file writing are left
out. Images are read into memory first. The front ends run alternately twice (A B A B) so
load changes hit all of them; the table gives frames/s of the faster round and the ratio to
mono-ground. ``--threads`` sets OpenCV's thread count (the cores the front end may use).
"""

from __future__ import annotations

import argparse
import time

import cv2

from bevfg.data import open_sequence
from bevfg.frontends import make_frontend


def frames_per_s(name: str, camera, images: list, stamps, k: int) -> float:
    """Frames per second of encode + up to ``k`` matches per frame over ``images``."""
    fe = make_frontend(name, camera=camera)
    window: list = []
    t0 = time.perf_counter()
    for n, (image, t) in enumerate(zip(images, stamps, strict=True)):
        code = fe.encode(image, n, float(t))
        for prev in reversed(window[-k:]):
            fe.match(prev, code)
        window.append(code)
    return len(images) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", required=True)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--compare", nargs="*", default=["ipm", "classic"])
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    seq = open_sequence(args.sequence)
    n = min(args.frames, len(seq))
    images = [seq.image(k) for k in range(n)]
    names = ["mono-ground", *args.compare]
    best = dict.fromkeys(names, 0.0)
    for _ in range(2):
        for name in names:
            best[name] = max(best[name], frames_per_s(name, seq.camera, images, seq.stamps[:n], args.k))
    c = seq.camera
    print(f"{n} frames of {c.width}x{c.height}, K={args.k} matches per frame, OpenCV threads {args.threads}")
    print("front end | frames/s | ratio to mono-ground")
    for name in names:
        print(f"{name} | {best[name]:.1f} | {best[name] / best['mono-ground']:.2f}")


if __name__ == "__main__":
    main()
