"""Ctrl-C during ``bevfg sim`` ends with one line, not a helper process's traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


def _helper_pids(parent: int) -> list[int]:
    """Children of ``parent`` that are multiprocessing spawns other than the resource tracker."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and b"multiprocessing" in cmd and b"resource_tracker" not in cmd:
            pids.append(int(stat.parent.name))
    return pids


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupted(tmp_path, rendering: bool, delay_s: float = 0.0) -> str:
    """Ctrl-C to a ``bevfg sim`` ``delay_s`` after its helper process runs (and, with ``rendering``,
    it has written a frame); its stderr after it asserted the exit code 130."""
    out = tmp_path / "sim"
    # 320x128 frames have enough ground hits for the albedo helper process that 2 threads start.
    # 2000 frames: far more than it renders before the signal, so the run cannot end first.
    cmd = [sys.executable, "-m", "bevfg", "sim", "--config", "configs/sim/default.yaml", "--frames", "2000",
           "--out", str(out), "--threads", "2", "camera.width=320", "camera.height=128"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # A session of its own: the signal goes to its whole process group, as a terminal's Ctrl-C does.
    # SIGINT at its default in the child: a test run started in the background (``cmd &``) ignores
    # it, Python then keeps it ignored, and no Ctrl-C would reach the command.
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=_default_sigint)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not ((not rendering or next(out.rglob("*.png"), None)) and _helper_pids(p.pid)):
            assert p.poll() is None and time.monotonic() < deadline, "sim did not start with a helper"
            time.sleep(0.05 if not rendering else 0.2)
        time.sleep(delay_s)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    return err


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs Linux /proc to see the helper processes")
def test_ctrl_c_during_sim_prints_no_traceback(tmp_path):
    err = _interrupted(tmp_path, rendering=True)
    assert "bevfg sim: interrupted" in err, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs Linux /proc to see the helper processes")
def test_ctrl_c_during_sim_start_up_prints_no_traceback(tmp_path):
    # The helper has started and builds the scene while this process imports Open3D (about a
    # second), whose C initialisation, interrupted, fails with "ImportError: initialization failed".
    err = _interrupted(tmp_path, rendering=False, delay_s=0.5)
    assert "bevfg sim: interrupted" in err, err
    assert "Traceback" not in err and "Error" not in err, err
