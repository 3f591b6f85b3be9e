"""What a run imports: heavy modules only where they are needed (each import is resident memory)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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


def test_a_monitor_that_agrees_with_its_reference_does_not_import_scipy_stats():
    r = subprocess.run([sys.executable, "-c", _MONITOR], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["agree"] == [None, False]
    verdict, imported = got["disagree"]
    assert "0.20x the wheel's" in verdict and imported  # the chi-square quantile still decides
