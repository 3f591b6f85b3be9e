"""A run's memory: heavy modules imported only where needed, the front end's memory given back after the loop."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from bevfg.frontends import FrameCode, FrontEnd
from bevfg.pipeline.run import RunOptions, run_sequence
from bevfg.types import RelativePose

REPO = Path(__file__).resolve().parents[3]

# A wheel monitor fed agreeing steps, then steps a fifth of the wheel's; after each verdict,
# whether scipy.stats (~70 MB resident) has been imported.
_MONITOR = """
import json, sys
from bevfg.pipeline.autoselect import make_monitor
m = make_monitor("wheel")
for _ in range(10):
    m.add((1.02, 0.01**2), (1.0, 0.01**2))
agree = (m.verdict(), "scipy.stats" in sys.modules)
for _ in range(20):
    m.add((0.2, 0.01**2), (1.0, 0.01**2))
disagree = (m.verdict(), "scipy.stats" in sys.modules)
print(json.dumps({"agree": agree, "disagree": disagree}))
"""


def test_the_monitor_never_imports_scipy_stats():
    r = subprocess.run([sys.executable, "-c", _MONITOR], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["agree"] == [None, False]
    verdict, imported = got["disagree"]
    assert "0.20x the wheel's" in verdict and not imported  # the chi-square quantile is numpy's


class _Recording(FrontEnd):
    """Identity steps; records the order of its calls."""

    name = "recording"
    description = "identity steps, calls recorded"

    def __init__(self):
        self.calls = []

    def encode(self, image, k, t, attitude=None):
        self.calls.append(("encode", k))
        return FrameCode(k, t, None)

    def match(self, ci, cj, prior=None):
        return RelativePose(ci.k, cj.k, np.eye(3), np.diag([1e-4, 1e-4, 1e-6]), 1.0, True, {})

    def release_memory(self):
        self.calls.append(("release", None))


def test_the_run_releases_the_front_ends_memory_once_after_its_last_frame(tiny_sim_root, tmp_path):
    fe = _Recording()
    opts = RunOptions(end=6, plots=False)
    run_sequence(tiny_sim_root / "sequences" / "00", tmp_path / "run", opts, progress=False, frontend=fe)
    assert fe.calls == [*(("encode", k) for k in range(6)), ("release", None)]
