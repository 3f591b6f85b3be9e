"""End-to-end throughput of bevfg run (encode + K matches + graph per frame): ONNX Runtime vs torch.

    .venv/bin/python bench/bench_pipeline.py [--sequence data/sim/sequences/90] [--frames 60] [--reexport] [--threads N]
    .venv/bin/python bench/bench_pipeline.py --sequence SEQ --wheel '' --frames 16   # a sequence without a wheel log

Runs the shipped model over the same frames with each backend, alternating twice (A B A B)
so load changes hit both, and prints frames/s and the ratio. Plots are off; the table and
all trajectory files are still written (to a temporary directory). ``--reexport`` adds a
third run per round, "onnx-new": the ONNX backend on a temporary copy of the model
directory whose graphs are exported again with the current network/export.py, so an
export change is measured before the shipped model is re-exported. ``--threads N`` gives
both backends N threads (torch.set_num_threads, ONNX Runtime intra-op threads); by default
each library picks its own (one per core on both).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from bevfg.pipeline.run import DEFAULT_MODEL, RunOptions, resolve_frontend, resolve_model, run_sequence


def _reexported(model: Path, out: Path) -> Path:
    """A copy of the model directory with encoder.onnx / matcher.onnx written by the current export code."""
    from network.checkpoint import model_from_checkpoint
    from network.export import export_onnx

    shutil.copytree(model, out, ignore=shutil.ignore_patterns("*.onnx"))
    net, _ = model_from_checkpoint(out / "model.pt")
    export_onnx(net, out)
    return out


def _frontend(args, opts: RunOptions):
    """The run's front end with ``args.threads`` ONNX Runtime threads, or None (run_sequence builds its own)."""
    if not args.threads or opts.backend != "onnx":
        return None
    from bevfg.data import open_sequence
    from bevfg.frontends import make_frontend
    from network.onnx_runner import OnnxOdometry

    model = resolve_model(opts)
    fe = make_frontend(resolve_frontend(opts), camera=open_sequence(args.sequence).camera, model=model, backend="onnx")
    fe._onnx = OnnxOdometry.from_dir(fe.onnx_dir, threads=args.threads)  # the same pair, with N threads
    return fe


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequence", default="data/sim/sequences/90")
    ap.add_argument("--frames", type=int, default=60, help="frames processed per run (after the stride)")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--model", default=str(DEFAULT_MODEL), help="model directory")
    ap.add_argument("--reexport", action="store_true", help="also run onnx on graphs exported by the current code")
    ap.add_argument("--threads", type=int, default=0, help="threads of both backends (0: the libraries' defaults)")
    ap.add_argument("--wheel", default="auto", help="wheel log to fuse ('auto': the sequence's; '' = none)")
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    end = args.frames * args.stride
    with tempfile.TemporaryDirectory() as tmp:
        models = {"onnx": ("onnx", args.model), "torch": ("torch", args.model)}
        if args.reexport:
            models = {"onnx": models["onnx"], "onnx-new": ("onnx", str(_reexported(Path(args.model), Path(tmp) / "m"))),
                      "torch": models["torch"]}  # fmt: skip
        rates: dict[str, list[float]] = {k: [] for k in models}
        for _ in range(2):
            for name, (backend, model) in models.items():
                kw = {"stride": args.stride, "end": end, "plots": False, "wheel": args.wheel}
                opts = RunOptions(backend=backend, model=model, **kw)
                with tempfile.TemporaryDirectory() as out:
                    t0, c0 = time.perf_counter(), time.process_time()
                    res = run_sequence(args.sequence, out, opts, progress=False, frontend=_frontend(args, opts))
                    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                rates[name].append(res.frames_per_s)
                print(f"{name:8s}: loop {res.frames_per_s:6.2f} frames/s ({args.frames} frames; "
                      f"whole run {wall:.1f} s wall, {cpu:.1f} s process CPU)")  # fmt: skip
    best = {b: max(v) for b, v in rates.items()}
    line = ", ".join(f"{b} {r:.2f} frames/s" for b, r in best.items())
    ratios = ", ".join(f"{b}/torch = {best[b] / best['torch']:.2f}" for b in best if b != "torch")
    print(f"best: {line}; {ratios}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
