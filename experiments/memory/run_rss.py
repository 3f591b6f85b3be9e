"""Peak resident memory of `bevfg run` per stage: RSS sampled in a thread, tagged with the stage.

Wraps the stage functions of ``bevfg.pipeline.run`` (set-up, frame loop, trajectory writing,
evaluation, plots, report) and prints, per stage, the RSS on entry and the highest RSS seen
while it ran, the frames of the loop after which the RSS grew by more than 2 MiB, then which
heavy modules were imported.

Usage: .venv/bin/python -m experiments.memory.run_rss SEQ --out OUT [bevfg run flags ...]
"""

from __future__ import annotations

import sys
import threading
import time


def _rss_kb(field: str = "VmRSS") -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


class Sampler:
    def __init__(self, dt: float = 0.05):
        self.stage, self.peaks, self.entry, self.order = "start", {}, {}, []
        self._stop = False
        self._t = threading.Thread(target=self._run, args=(dt,), daemon=True)
        self._t.start()

    def _run(self, dt):
        while not self._stop:
            rss = _rss_kb()
            self.peaks[self.stage] = max(self.peaks.get(self.stage, 0), rss)
            time.sleep(dt)

    def enter(self, stage):
        self.stage = stage
        self.entry.setdefault(stage, _rss_kb())
        if stage not in self.order:
            self.order.append(stage)

    def wrap(self, mod, name):
        fn = getattr(mod, name)

        def wrapped(*a, **k):
            prev = self.stage
            self.enter(name)
            try:
                return fn(*a, **k)
            finally:
                self.peaks[name] = max(self.peaks.get(name, 0), _rss_kb())
                self.enter(prev + "'")

        setattr(mod, name, wrapped)


def _wrap_steps(odometry_mod, grew: list) -> None:
    """Record (frame, RSS before, RSS after) of every ``Odometry.step`` that grew the RSS by > 2 MiB."""
    step = odometry_mod.Odometry.step

    def wrapped(self, image, t, k=None, attitude=None):
        before = _rss_kb()
        try:
            return step(self, image, t, k, attitude)
        finally:
            after = _rss_kb()
            if after - before > 2048:
                grew.append((k, before, after))

    odometry_mod.Odometry.step = wrapped


def main() -> None:
    s = Sampler()
    s.enter("imports")
    from bevfg import cli
    from bevfg.pipeline import odometry, report, run

    grew = []
    _wrap_steps(odometry, grew)

    for name in ("_setup", "_odometry_loop", "_write_trajectories"):
        s.wrap(run, name)
    for name in ("evaluate_run", "write_plots", "write_report"):
        s.wrap(report, name)
    s.enter("main")
    rc = cli.main(["run", *sys.argv[1:]])
    s._stop = True
    print(f"rc={rc}")
    for stage in s.order:
        print(f"{stage:<24} entry {s.entry[stage] / 1024:7.1f} MiB   peak {s.peaks.get(stage, 0) / 1024:7.1f} MiB")
    for k, before, after in grew:
        print(f"frame {k:>5}: RSS {before / 1024:7.1f} -> {after / 1024:7.1f} MiB")
    print(f"VmHWM {_rss_kb('VmHWM')} kB")
    heavy = ("torch", "onnxruntime", "open3d", "matplotlib", "gtsam", "cv2", "scipy", "PIL", "yaml")
    print("imported:", ", ".join(m for m in heavy if m in sys.modules))


if __name__ == "__main__":
    main()
