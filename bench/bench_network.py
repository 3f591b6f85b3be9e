"""Benchmark of the BEV-DWPVO network: torch eager vs onnxruntime, cpu and paper configs side by side.

For each config: parameter count, FLOPs per frame (``encode``) and per pair (``match``),
counted by ``torch.utils.flop_counter`` (convolutions and matrix products; element-wise
ops, softmax and the scatter of the splat are not counted), frames/s of ``encode`` and
pairs/s of ``match`` (batch 1, after warm-up) for torch eager and onnxruntime, measured
alternately in one run so machine load affects both alike, and — for the cpu config —
the time of one training step (batch of 4 pairs, forward + backward + Adam).

    .venv/bin/python bench/bench_network.py                 # both configs
    .venv/bin/python bench/bench_network.py --configs cpu --repeats 20
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from network.config import load_camera, load_network_config
from network.export import export_onnx
from network.losses import pose_loss
from network.model import BEVMaps, BEVOdometryNet
from network.onnx_runner import OnnxMaps, OnnxOdometry

CAMERAS = {"small": "sim", "resnet50": "kitti"}


def _flops(fn) -> float:
    with FlopCounterMode(display=False) as fc:
        fn()
    return float(fc.get_total_flops())


def _time_alternating(fns: dict, repeats: int) -> dict[str, float]:
    """Median seconds per call of each function, calls interleaved."""
    for f in fns.values():
        f()  # warm-up
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def bench_config(name: str, repeats: int, train_steps: int) -> dict:
    cfg = load_network_config(name)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, load_camera(CAMERAS[cfg.backbone], cfg)).eval()
    n_params = sum(p.numel() for p in net.parameters())
    rng = np.random.default_rng(0)
    imgs = rng.random((2, 3, cfg.image_height, cfg.image_width), dtype=np.float32)
    x = torch.from_numpy(imgs)
    with torch.no_grad():
        m = net.encode(x)
        mi, mj = BEVMaps(*(a[:1] for a in m[:3])), BEVMaps(*(a[1:] for a in m[:3]))
        enc_flops = _flops(lambda: net.encode(x[:1]))
        match_flops = _flops(lambda: net.match(mi, mj))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        enc_path, match_path = export_onnx(net, Path(d))
        export_s = time.perf_counter() - t0
        ort_net = OnnxOdometry(enc_path, match_path)
        om = ort_net.encode(imgs)
        omi, omj = OnnxMaps(*(a[:1] for a in om)), OnnxMaps(*(a[1:] for a in om))
        with torch.no_grad():
            t_enc = _time_alternating(
                {"torch": lambda: net.encode(x[:1]), "onnxruntime": lambda: ort_net.encode(imgs[:1])}, repeats
            )
            t_match = _time_alternating(
                {"torch": lambda: net.match(mi, mj), "onnxruntime": lambda: ort_net.match(omi, omj)}, repeats * 3
            )
    out = {
        "config": name,
        "input": f"{cfg.image_width}x{cfg.image_height}",
        "bev": f"{cfg.bev_rows}x{cfg.bev_cols}@{cfg.cell}m",
        "params": n_params,
        "encode_gflops": enc_flops / 1e9,
        "match_gflops": match_flops / 1e9,
        "export_s": export_s,
        "encode": t_enc,
        "match": t_match,
    }
    if train_steps:
        net.train()
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        B = 4
        xi = torch.rand(B, 3, cfg.image_height, cfg.image_width)
        xj = torch.rand(B, 3, cfg.image_height, cfg.image_width)
        T_gt = torch.eye(3).expand(B, 3, 3).clone()
        T_gt[:, 0, 2] = 2.0

        def step():
            est = net(xi, xj)
            loss, _ = pose_loss(est.T_ij, T_gt)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step()
        times = []
        for _ in range(train_steps):
            t = time.perf_counter()
            step()
            times.append(time.perf_counter() - t)
        out["train_step_s"] = float(np.median(times))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--repeats", type=int, default=10, help="timed encode calls per backend (match: 3x)")
    ap.add_argument("--train-steps", type=int, default=5, help="timed training steps (cpu-sized configs only)")
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0 = default)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    rows = []
    for name in args.configs:
        small = load_network_config(name).backbone == "small"
        r = bench_config(name, args.repeats if small else max(2, args.repeats // 3), args.train_steps if small else 0)
        rows.append(r)
        print(
            f"\n[{name}] input {r['input']}, BEV {r['bev']}, {r['params'] / 1e6:.2f} M parameters, "
            f"encode {r['encode_gflops']:.2f} GFLOPs/frame, match {r['match_gflops']:.3f} GFLOPs/pair, "
            f"export {r['export_s']:.1f} s"
        )
        print(f"  {'':12s} {'encode ms':>10s} {'frames/s':>9s} {'match ms':>9s} {'pairs/s':>8s}")
        for be in ("torch", "onnxruntime"):
            e, m = r["encode"][be], r["match"][be]
            print(f"  {be:12s} {e * 1e3:10.1f} {1 / e:9.1f} {m * 1e3:9.2f} {1 / m:8.1f}")
        print(
            f"  onnxruntime / torch speed: encode {r['encode']['torch'] / r['encode']['onnxruntime']:.2f}x, "
            f"match {r['match']['torch'] / r['match']['onnxruntime']:.2f}x"
        )
        if "train_step_s" in r:
            print(f"  training step, batch of 4 pairs (fwd + bwd + Adam): {r['train_step_s']:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
