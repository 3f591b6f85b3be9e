"""End-to-end throughput of bevfg run (encode + K matches + graph per frame): ONNX Runtime vs torch.

    .venv/bin/python bench/bench_pipeline.py [--sequence data/sim/sequences/90] [--frames 60]

Runs the shipped model over the same frames with each backend, alternating twice (A B A B)
so load changes hit both, and prints frames/s and the ratio. Plots are off; the table and
all trajectory files are still written (to a temporary directory).
"""

from __future__ import annotations

import argparse
import tempfile
import time

from bevfg.pipeline.run import RunOptions, run_sequence


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequence", default="data/sim/sequences/90")
    ap.add_argument("--frames", type=int, default=60, help="frames processed per run (after the stride)")
    ap.add_argument("--stride", type=int, default=3)
    args = ap.parse_args()
    end = args.frames * args.stride
    rates: dict[str, list[float]] = {"onnx": [], "torch": []}
    for _ in range(2):
        for backend in ("onnx", "torch"):
            opts = RunOptions(backend=backend, stride=args.stride, end=end, plots=False, wheel="auto")
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                res = run_sequence(args.sequence, out, opts, progress=False)
                wall = time.perf_counter() - t0
            rates[backend].append(res.frames_per_s)
            print(f"{backend:5s}: loop {res.frames_per_s:6.2f} frames/s ({args.frames} frames; whole run {wall:.1f} s)")
    best = {b: max(v) for b, v in rates.items()}
    print(f"best: onnx {best['onnx']:.2f} frames/s, torch {best['torch']:.2f} frames/s, "
          f"onnx/torch = {best['onnx'] / best['torch']:.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
