"""Every intermediate tensor of a model's ``encoder.onnx`` on one frame of a sequence, largest first.

Each node output is made a graph output, the graph run once under ONNX Runtime (one thread) on
the frame as the run prepares it; prints the count and total size, the total per network stage
(the first part of the node names), then the largest tensors with the op that makes them. What
is live at once depends on how ONNX Runtime reuses buffers.

Usage: .venv/bin/python -m experiments.memory.encoder_tensors SEQ [--frame K] [--model DIR] [--top N]
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    import onnx
    import onnxruntime as ort

    from bevfg.data import open_sequence
    from bevfg.frontends import make_frontend
    from bevfg.pipeline.run import LEVELLED_MODEL, _frame_attitudes

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq")
    ap.add_argument("--frame", type=int, default=12)
    ap.add_argument("--model", default=str(LEVELLED_MODEL))
    ap.add_argument("--top", type=int, default=20)
    a = ap.parse_args()
    seq = open_sequence(a.seq)
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=a.model, backend="onnx")
    feeds = {"images": fe._prepare(seq.image(a.frame))}
    if fe.needs_attitude:
        att, _ = _frame_attitudes(fe, seq.root, seq.imu, f"{seq.root}: its IMU log", seq.stamps[[a.frame]])
        feeds["attitude"] = np.asarray(att, np.float32).reshape(1, 2)
    m = onnx.load(str(fe.onnx_dir / "encoder.onnx"))
    outs = {o.name for o in m.graph.output}
    made = [(o, node.op_type) for node in m.graph.node for o in node.output if o and o not in outs]
    m.graph.output.extend(onnx.ValueInfoProto(name=o) for o, _ in made)
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.log_severity_level = 1, 3
    sess = ort.InferenceSession(m.SerializeToString(), so, providers=["CPUExecutionProvider"])
    res = sess.run([o for o, _ in made], feeds)
    rows = sorted(((r.nbytes, o, op, r.shape, r.dtype) for (o, op), r in zip(made, res, strict=True)), reverse=True)
    print(f"{len(rows)} tensors, {sum(r[0] for r in rows) / 2**20:.1f} MiB in all (frame {a.frame})")
    by_module: dict[str, int] = {}
    for nb, o, *_ in rows:  # node outputs are named /module/...: the network stage that makes them
        key = o.split("/")[1] if o.count("/") > 1 else "(top level)"
        by_module[key] = by_module.get(key, 0) + nb
    print("  ".join(f"{k} {v / 2**20:.1f} MiB" for k, v in sorted(by_module.items(), key=lambda kv: -kv[1])[:6]))
    for nb, o, op, shape, dt in rows[: a.top]:
        print(f"{nb / 2**20:8.2f} MiB  {op:<16} {shape!s:<22} {dt!s:<8} {o}")


if __name__ == "__main__":
    main()
