"""Where the shipped model's time goes: encode and match, torch vs ONNX Runtime, per thread count.

    .venv/bin/python bench/bench_onnx.py [--model models/bevdwpvo-cpu] [--threads 1 2] [--profile]
    .venv/bin/python bench/bench_onnx.py --model models/bevdwpvo-cpu-level   # the levelled model
    .venv/bin/python bench/bench_onnx.py --camera SEQUENCE_DIR   # lifted for that sequence's camera

``--camera SEQUENCE_DIR`` lifts both backends for the sequence's camera (what ``bevfg run``
does there: torch rebuilds its voxel indices, the ONNX pair is exported for the camera) and
feeds them the sequence's first two frames, cropped and resized as the front end does;
the model directory's own graphs are then not timed (they are baked for another camera).

The checkpoint is exported with the current network/export.py to a temporary directory
("ort"); the ONNX files in the model directory are timed beside it ("ort shipped") when
present, so an export change is measured against the old graphs in the same run. For each
thread count (torch.set_num_threads and the runner's intra-op threads alike), torch and the
ORT sessions are timed alternately in rounds of several calls; the table gives the median
over rounds of the per-call wall time and process CPU time (all threads), batch 1, and
the ratio to torch. ``--profile`` adds ONNX Runtime's per-node profile
(SessionOptions.enable_profiling, one thread): the most expensive op types and nodes.
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from network.checkpoint import model_from_checkpoint
from network.export import ENCODER_FILE, MATCHER_FILE, export_onnx
from network.onnx_runner import OnnxMaps, OnnxOdometry

NAMES = ("w_pos", "w_valid", "desc")  # encoder outputs; the matcher's inputs are NAME_i, NAME_j


def _per_call(fn, calls: int) -> tuple[float, float]:
    """(wall, cpu) seconds per call, averaged over ``calls`` calls."""
    t, c = time.perf_counter(), time.process_time()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t) / calls, (time.process_time() - c) / calls


def _time_alternating(fns: dict, rounds: int, calls: int) -> dict[str, tuple[float, float]]:
    """Median over rounds of (wall, cpu) seconds per call of each function; rounds interleaved."""
    for f in fns.values():
        f()
        f()  # warm-up (first runs allocate)
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            times[k].append(_per_call(f, calls))
    return {k: (float(np.median([w for w, _ in v])), float(np.median([c for _, c in v]))) for k, v in times.items()}


def _node_profile(path: Path, feeds: dict, runs: int, top: int) -> None:
    """Print the op types and nodes that take the most kernel time under ONNX Runtime (one thread)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.enable_profiling = True
    opts.log_severity_level = 3
    with tempfile.TemporaryDirectory() as tmp:
        opts.profile_file_prefix = str(Path(tmp) / path.stem)
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        feeds = {i.name: feeds[i.name] for i in sess.get_inputs()}
        for _ in range(runs):
            sess.run(None, feeds)
        events = json.loads(Path(sess.end_profiling()).read_text())
    by_op, by_node = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            by_op[e["args"]["op_name"]] += e["dur"]
            by_node[(e["name"].removesuffix("_kernel_time"), e["args"]["op_name"])] += e["dur"]
    total = sum(by_op.values())
    print(f"  {path.name}: {total / runs / 1e3:.2f} ms of kernels per run (one thread, {runs} runs)")
    for op, us in by_op.most_common(top):
        print(f"    {op:20s} {us / runs / 1e3:7.2f} ms {100 * us / total:5.1f} %")
    for (node, op), us in by_node.most_common(top):
        print(f"    {node[:56]:56s} {op:16s} {us / runs / 1e3:7.2f} ms")


def _sequence_frames(net, sequence: str) -> list[np.ndarray]:
    """Lift ``net`` for the sequence's camera; its first two frames as (1, 3, H, W) network inputs."""
    from bevfg.data import open_sequence
    from network.dataset import input_camera, preprocess

    seq = open_sequence(sequence)
    cam = input_camera(seq.camera, net.cfg)
    net.set_camera(cam)
    size = (net.cfg.image_width, net.cfg.image_height)
    print(f"{sequence}: camera {seq.camera.width}x{seq.camera.height}, at the network input fx {cam.K[0, 0]:.1f} px")
    return [
        (preprocess(seq.image(k), size, net.cfg.crop_top).astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()
        for k in (0, 1)
    ]


def _attitude(net) -> np.ndarray | None:
    """A small (1, 2) pitch, roll for a levelled model (network ``attitude: given``), else None."""
    return np.array([[0.004, -0.002]], dtype=np.float32) if net.cfg.attitude == "given" else None


def _time_split(net, dirs: dict[str, Path], imgs: list, threads: int, rounds: int, calls: int):
    """Per-call (wall, cpu) seconds of encode and of match, torch and each ONNX export, ``threads`` threads."""
    torch.set_num_threads(threads)
    x = torch.from_numpy(imgs[0])
    att = _attitude(net)
    a_t = None if att is None else torch.from_numpy(att)
    with torch.no_grad():
        mi, mj = (net.encode(torch.from_numpy(a), attitude=a_t) for a in imgs)
        oi, oj = (OnnxMaps(*(t.numpy() for t in m[:3])) for m in (mi, mj))
        enc = {"torch": lambda: net.encode(x, attitude=a_t)}
        mat = {"torch": lambda: net.match(mi, mj)}
        for k, d in dirs.items():
            r = OnnxOdometry(d / ENCODER_FILE, d / MATCHER_FILE, threads=threads, deterministic=False)
            enc[k] = lambda r=r: r.encode(imgs[0], att)
            mat[k] = lambda r=r: r.match(oi, oj)
        return _time_alternating(enc, rounds, calls), _time_alternating(mat, rounds, 2 * calls)


def _print_split(threads: int, t_enc: dict, t_mat: dict) -> None:
    print(f"threads = {threads}: ms per call (wall / cpu), ratio to torch (wall / cpu)")
    for k in t_enc:
        cells = []
        for t in (t_enc, t_mat):
            (w, c), (w0, c0) = t[k], t["torch"]
            cells.append(f"{1e3 * w:6.1f} / {1e3 * c:6.1f}  ({w / w0:4.2f} / {c / c0:4.2f})")
        print(f"  {k:12s} encode {cells[0]}   match {cells[1]}")
    w0 = t_enc["torch"][0] + t_mat["torch"][0]
    for k in t_enc:
        if k != "torch":
            w = t_enc[k][0] + t_mat[k][0]
            print(f"  encode + match, wall: torch {1e3 * w0:.1f} ms, {k} {1e3 * w:.1f} ms; torch / {k} = {w0 / w:.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="models/bevdwpvo-cpu", help="model directory (model.pt [+ *.onnx])")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (median taken)")
    ap.add_argument("--calls", type=int, default=8, help="encoder calls per round (the matcher gets 2x)")
    ap.add_argument("--profile", action="store_true", help="ONNX Runtime per-node profile of each export")
    ap.add_argument("--camera", default=None, help="sequence directory: lift for its camera, time on its frames")
    args = ap.parse_args()
    model = Path(args.model)
    net, _ = model_from_checkpoint(model / "model.pt")
    net.eval()
    cfg = net.cfg
    if args.camera:
        imgs = _sequence_frames(net, args.camera)
    else:
        rng = np.random.default_rng(0)
        imgs = [rng.random((1, 3, cfg.image_height, cfg.image_width), dtype=np.float32) for _ in range(2)]
    with tempfile.TemporaryDirectory() as tmp:
        export_onnx(net, tmp)
        dirs = {"ort": Path(tmp)}
        if not args.camera and (model / ENCODER_FILE).is_file() and (model / MATCHER_FILE).is_file():
            dirs["ort shipped"] = model
        for threads in args.threads:
            _print_split(threads, *_time_split(net, dirs, imgs, threads, args.rounds, args.calls))
        if args.profile:
            print("ONNX Runtime per-node profile:")
            feeds = {}
            with torch.no_grad():
                att = _attitude(net)
                for side, a in zip("ij", imgs, strict=True):
                    maps = net.encode(torch.from_numpy(a), attitude=None if att is None else torch.from_numpy(att))
                    feeds.update({f"{n}_{side}": t.numpy() for n, t in zip(NAMES, maps[:3], strict=True)})
            for k, d in dirs.items():
                print(f" {k}:")
                enc_feeds = {"images": imgs[0]} if att is None else {"images": imgs[0], "attitude": att}
                _node_profile(d / ENCODER_FILE, enc_feeds, 20, 8)
                _node_profile(d / MATCHER_FILE, feeds, 40, 8)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
