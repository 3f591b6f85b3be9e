"""Forward motion of consecutive edges: the image-only learned model next to the IPM front end.

The figures behind ``--frontend auto``'s probe (docs/pipeline.md, "Choosing the front end"):
the learned step, the IPM step (each with its stated sigma) and the ground truth for the
first N consecutive edges at stride 3.

    PYTHONPATH=$PWD .venv/bin/python experiments/autoselect/probe_forward.py SEQ_DIR [N]
"""

from __future__ import annotations

import sys

import numpy as np

from bevfg.data import open_sequence
from bevfg.frontends import make_frontend
from bevfg.geometry import se2_relative, se2_xyt
from bevfg.pipeline.run import DEFAULT_MODEL


def main(seq_dir: str, n: int = 12, stride: int = 3) -> None:
    seq = open_sequence(seq_dir)
    learned = make_frontend("bev-dwpvo", camera=seq.camera, model=DEFAULT_MODEL, backend="torch")
    ipm = make_frontend("ipm", camera=seq.camera)
    gt = seq.gt_se2
    prev, rows = None, []
    for k in range(0, stride * n + 1, stride):
        image = seq.image(k)
        cur = (learned.encode(image, k, seq.stamps[k]), ipm.encode(image, k, seq.stamps[k]))
        if prev is not None:
            rl, rg = learned.match(prev[0], cur[0]), ipm.match(prev[1], cur[1])
            g = se2_xyt(se2_relative(gt[k - stride], gt[k]))[0]
            rows.append((se2_xyt(rl.T_ij)[0], se2_xyt(rg.T_ij)[0], g))
            print(f"{k:4d} learned {rows[-1][0]:.3f} ± {np.sqrt(rl.cov[0, 0]):.3f}  "
                  f"ipm {rows[-1][1]:.3f} ± {np.sqrt(rg.cov[0, 0]):.3f}  truth {g:.3f}")  # fmt: skip
        prev = cur
    a = np.asarray(rows)
    print(f"sums: learned {a[:, 0].sum():.2f}  ipm {a[:, 1].sum():.2f}  truth {a[:, 2].sum():.2f} m")
    print(f"median ipm / learned per edge {np.median(a[:, 1] / a[:, 0]):.2f}")


if __name__ == "__main__":
    main(sys.argv[1], *(int(v) for v in sys.argv[2:3]))
