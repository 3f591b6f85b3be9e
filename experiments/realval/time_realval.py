"""CPU seconds of one real-clip validation (network.realval) of the shipped image-only model on three clips.

    .venv/bin/python -m experiments.realval.time_realval data/kitti06_snippet data/kitti07_snippet \\
        data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync

One thread; the clips opened (images read once), then two validations, the second timed in
process CPU seconds (user + system, so the figure does not depend on other jobs sharing the cores)
and in wall-clock seconds.
"""

from __future__ import annotations

import resource
import sys
import time

import torch


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main() -> int:
    from network.checkpoint import model_from_checkpoint
    from network.realval import format_rows, open_real_clips, validate_real

    torch.set_num_threads(1)
    model, _ = model_from_checkpoint("models/bevdwpvo-cpu/model.pt")
    clips = open_real_clips(sys.argv[1:], model.cfg, (3, 6, 9), 24)
    validate_real(model, clips, (3, 6, 9), "cpu")
    c0, t0 = _cpu(), time.time()
    rows = validate_real(model, clips, (3, 6, 9), "cpu")
    cpu, wall, frames = _cpu() - c0, time.time() - t0, [len(c.frames) for c in clips]
    print(f"one validation: {cpu:.1f} CPU s, {wall:.1f} s wall; frames {frames}")
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
