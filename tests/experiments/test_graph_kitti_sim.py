"""experiments/graph_kitti_sim.py: the KITTI-00 back-end study runs and writes every row."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_study_script_runs(tmp_path, kitti00_gt):
    from experiments import graph_kitti_sim

    out = tmp_path / "study.md"
    argv = ["--gt", str(kitti00_gt), "--frames", "250", "--runs", "1", "--nees-frames", "60", "--out", str(out)]
    assert graph_kitti_sim.main(argv) == 0
    text = out.read_text()
    for needle in ("raw chain", "fixed-lag (huber)", "batch (cauchy+wheel)", "NEES", "no outliers, no kernel"):
        assert needle in text, needle
