"""The adaptation study's per-gap forward ratio from a hand-written edges.csv."""

from __future__ import annotations

import pytest

from experiments.adapt.table import forward_ratios

HEADER = "i,j,x,y,ok,gt_x\n"


def test_forward_ratio_per_gap_sums_the_ok_edges(tmp_path):
    rows = [
        "0,3,1.0,0,1,2.0",
        "3,6,2.0,0,1,2.0",  # gap 3: (1 + 2) / (2 + 2) = 0.75
        "0,6,3.0,0,1,6.0",
        "3,9,9.0,0,0,6.0",  # gap 6: the failed edge is left out -> 0.5
        "6,9,1.0,0,1,nan",  # no ground truth: left out
    ]
    path = tmp_path / "edges.csv"
    path.write_text(HEADER + "\n".join(rows) + "\n")
    r = forward_ratios(path)
    assert r[3] == (pytest.approx(0.75), 2)
    assert r[6] == (pytest.approx(0.5), 1)
