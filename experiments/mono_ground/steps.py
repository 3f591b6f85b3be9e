"""Consecutive steps of mono-ground against ground truth, with front-end settings overridden.

    python -m experiments.mono_ground.steps SEQ [SEQ ...] [--block 16] [name=value ...]

Runs only the consecutive pairs (no skip edges, no graph) through ``MonoGroundFrontEnd`` built with
the given keyword overrides (values parsed as Python literals), and prints per block of frames the
steps' length over the ground truth's, the yaw error and the share of road-scaled steps; then per
sequence the path ratio of the chained steps and the last heading's error. A diagnosis of the scale,
not a replacement for ``bevfg run``'s metrics.
"""

from __future__ import annotations

import ast
import sys

import numpy as np

from bevfg.data.detect import open_sequence
from bevfg.frontends import make_frontend
from bevfg.geometry import se2_relative, se2_xyt


def run(path: str, kw: dict, block: int) -> tuple[float, float]:
    seq = open_sequence(path)
    fe = make_frontend("mono-ground", seq.camera, **kw)
    gt = seq.gt_se2
    prev = fe.encode(seq.image(0), 0, float(seq.stamps[0]))
    rows = []
    for k in range(1, len(seq)):
        code = fe.encode(seq.image(k), k, float(seq.stamps[k]))
        rel = fe.match(prev, code)
        g = se2_xyt(se2_relative(gt[k - 1], gt[k]))
        e = se2_xyt(rel.T_ij) if rel.ok else np.full(3, np.nan)
        rows.append((*e, *g, rel.diagnostics.get("scale_source", 0.0)))
        prev = code
    a = np.array(rows)
    L, Lg = np.hypot(a[:, 0], a[:, 1]), np.hypot(a[:, 3], a[:, 4])
    for b in range(0, len(a), block):
        s = slice(b, b + block)
        ok = np.isfinite(L[s])
        print(
            f"  {seq.name} {b:4d}-{min(b + block, len(a)):4d}  ratio {np.nansum(L[s]) / Lg[s][ok].sum():.3f}"
            f"  gt {Lg[s].sum():6.2f} m {np.degrees(a[s, 5].sum()):7.2f} deg"
            f"  yaw err {np.degrees(np.nansum(a[s, 2] - a[s, 5])):6.2f} deg  road {np.mean(a[s, 6] == 1):.2f}"
        )
    path_ratio = float(np.nansum(L) / Lg.sum())
    head = float(np.degrees(np.nansum(a[:, 2]) - a[:, 5].sum()))
    print(f"{path}: path ratio {path_ratio:.4f}, heading error {head:+.2f} deg, {np.isnan(L).sum()} failed")
    return path_ratio, head


def main(argv: list[str]) -> None:
    block, kw, seqs = 16, {}, []
    it = iter(argv)
    for a in it:
        if a == "--block":
            block = int(next(it))
        elif "=" in a:
            k, v = a.split("=", 1)
            kw[k] = ast.literal_eval(v)
        else:
            seqs.append(a)
    for s in seqs:
        run(s, kw, block)


if __name__ == "__main__":
    main(sys.argv[1:])
