"""Does a model's BEV match at zero motion instead of the true motion? (experiments/forward_motion/NOTES.md §2)

    .venv/bin/python -m experiments.diagnoses.diagnose_static_matching runs/study/cpu/final.ckpt data/sim/sequences/20

Finds straight pairs about 2 m apart in the sequence and prints the mean cosine similarity
of the BEV features and of the descriptors between the two frames at zero shift and at the
true shift (whole cells). A model that sees forward motion has true-shift > zero-shift.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import torch.nn.functional as F

from bevfg.data import open_sequence
from bevfg.geometry import se2_xyt
from network.checkpoint import model_from_checkpoint
from network.dataset import FrameStore


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("sequence")
    args = ap.parse_args()
    model, _ = model_from_checkpoint(args.checkpoint)
    seq = open_sequence(args.sequence)
    store = FrameStore([seq], model.cfg, camera=model.camera)
    g = seq.gt_se2
    rows = []
    for k in range(len(seq)):
        for gap in range(1, 12):
            if k + gap < len(seq):
                x, y, t = se2_xyt(np.linalg.inv(g[k]) @ g[k + gap])
                if abs(y) < 0.05 and abs(t) < 0.005 and 1.8 < x < 2.2:
                    rows.append([0, k, k + gap])
                    break
    rows = np.array(rows[::4][:8])
    if not len(rows):
        raise SystemExit("no straight 2 m pairs in this sequence")
    with torch.no_grad():
        a, b = store.batch(rows, None, "cpu")
        bev_a, _ = model.lift(model.image_encoder(a))
        bev_b, _ = model.lift(model.image_encoder(b))
        ma, mb = model.encode(a), model.encode(b)
    c = model.cfg
    for name, A, B in (("BEV features", bev_a, bev_b), ("descriptors", ma.desc, mb.desc)):
        zero, true = [], []
        for k, (_, i, j) in enumerate(rows):
            s = round(se2_xyt(np.linalg.inv(g[i]) @ g[j])[0] / c.cell)  # rows of forward motion
            Ai, Bj = F.normalize(A[k], dim=0), F.normalize(B[k], dim=0)
            r0, r1, c0, c1 = 10, c.bev_rows - 14, c.bev_cols // 4, 3 * c.bev_cols // 4
            zero.append((Ai * Bj).sum(0)[r0:r1, c0:c1].mean().item())
            true.append((Ai[:, r0 + s : r1 + s] * Bj[:, r0:r1]).sum(0)[:, c0:c1].mean().item())
        print(f"{name:13s} cosine at zero shift {np.mean(zero):.3f}, at the true shift {np.mean(true):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
