"""Ways to build the online output from the fixed-lag solves, on a fast straight drive and a turning one.

Each option is computed from the same solves (the estimates of every frame in the window
after each frame is added), so only the output differs:

- ``estimate``: each frame's own estimate in the solve that added it (``outputs: estimate``);
- ``pose chain``: the previous output pose composed with the solve's step ``X(k-1)^-1 X(k)``
  (heading included: a heading the solve corrects later stays wrong in the output);
- ``step chain``: the previous output position moved by the solve's step, with the solve's
  heading of frame k;
- ``chained``: the step chain plus the solve's move of frame k - 1 relative to the window's
  oldest frame (``outputs: chained``, the shipped output; computed here independently of
  :mod:`graph.chain` and checked against ``SlidingWindowSmoother.online``).

Drives: the 25 m/s straight drive of tests/graph/test_online_fusion.py (``wheel_gyro``, its
lateral RMS per step and final error; gyro off for reference) and the turning drive of
tests/graph/test_fusion_sim_drive.py (each fused variant's RTE, RRE and final drift; also its
fixed-lag output with each ``outputs`` setting)::

    .venv/bin/python -m experiments.diagnoses.online_output_options
"""

from __future__ import annotations

import numpy as np

import graph.smoother
from bevfg.geometry import se2, se2_relative, se2_xyt
from experiments import fusion_sim_edges as fse
from experiments.diagnoses.online_zigzag import N, drive
from graph.config import load_graph_config
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import simulate_visual_edges

OPTIONS = ("estimate", "pose chain", "step chain", "chained")
TURNING = ("visual graph", "visual + wheel", "visual + gyro", "visual + wheel + gyro")


def _rot(th: float) -> np.ndarray:
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


class Recorder(graph.smoother.SlidingWindowSmoother):
    """The smoother, also building each option's online output from the window's estimates."""

    def add_frame(self, k, t, visual=(), wheel=None, gyro=None):
        out = super().add_frame(k, t, visual, wheel, gyro)
        now = {f: self._window.estimate(f) for f in self.window_ids()}
        if not hasattr(self, "options"):
            self.options, self._before = {o: {k: now[k]} for o in OPTIONS}, now
            return out
        kp, before, opt = self._ids[-2], self._before, self.options
        step, th = se2_relative(now[kp], now[k]), float(se2_xyt(now[k])[2])
        opt["estimate"][k] = now[k]
        opt["pose chain"][k] = opt["pose chain"][kp] @ step
        P = opt["step chain"][kp]
        t_step = P[:2, 2] + _rot(se2_xyt(P)[2]) @ step[:2, 2]
        opt["step chain"][k] = se2(t_step[0], t_step[1], th)
        o = next(f for f in now if f in before)  # the window's oldest frame, in both solves
        within = se2_relative(now[o], now[kp])[:2, 2] - se2_relative(before[o], before[kp])[:2, 2]
        C = opt["chained"][kp]
        t_c = C[:2, 2] + _rot(se2_xyt(C)[2]) @ step[:2, 2] + now[o][:2, :2] @ within
        opt["chained"][k] = se2(t_c[0], t_c[1], th)
        self._before = now
        return out

    def option(self, name: str) -> np.ndarray:
        """(N, 3, 3) online output of option ``name``."""
        return np.array([self.options[name][k] for k in self._ids])


def straight() -> None:
    """The straight drive: lateral RMS per step and final error of each option."""
    gt, stamps, edges, wheel, imu = drive(0)
    print("| straight drive, 25 m/s | " + " | ".join(OPTIONS) + " |")
    print("|---" * (len(OPTIONS) + 1) + "|")
    for name, ov in (("wheel_gyro", []), ("gyro off", ["sensors.gyro=false"])):
        cfg = load_graph_config("wheel_gyro", ov)
        s = Recorder(cfg, log_warnings=False)
        for k in range(N):
            w = integrate_wheel(wheel, stamps[k - 1], stamps[k], cfg) if k else None
            g = integrate_gyro(imu, stamps[k - 1], stamps[k], cfg) if k else None
            s.add_frame(k, stamps[k], edges[k], w, g)
        np.testing.assert_allclose(s.option("chained"), s.online().poses, atol=1e-9)
        cells = []
        for o in OPTIONS:
            P = s.option(o)
            lat = float(np.sqrt(np.mean(se2_relative(P[:-1], P[1:])[:, 1, 2] ** 2)))
            cells.append(f"{lat:.3f} m, final {np.hypot(*(P[-1, :2, 2] - gt[-1, :2, 2])):.1f} m")
        print(f"| {name}: lateral RMS, final error | " + " | ".join(cells) + " |")


def turning() -> None:
    """The turning drive: RTE %, RRE °/100 m and final drift m of each option's online output."""
    d = fse.synthetic_drive(0)
    edges, _ = simulate_visual_edges(d.gt, fse.visual_sim(0.05, 0.3, 0.02), np.random.default_rng(0))
    flat = [e for es in edges for e in es]
    frames = np.arange(len(d.stamps))
    rows, lag_rows = [], []
    for name, graph_name, log_name, gyro, sets, *_ in fse.VARIANTS:
        if name not in TURNING:
            continue
        log = {"wheel": d.wheel, "speed": d.speed}.get(log_name)
        on = [f"sensors.wheel={str(log is not None).lower()}", f"sensors.gyro={str(gyro).lower()}"]
        cells, lag = [], []
        for outputs in ("estimate", "chained"):
            cfg = load_graph_config(graph_name, (*on, *sets, f"outputs={outputs}"))
            _, s, _ = fse.fuse_frames(cfg, frames, d.stamps, flat, log, d.imu if gyro else None, False)
            lag.append(" / ".join(f"{x:.2f}" for x in fse.score(d, s.smoothed())))
        tr = s.online()
        for o in OPTIONS:
            cells.append(" / ".join(f"{x:.2f}" for x in fse.score(d, type(tr)(tr.stamps, s.option(o), tr.frame_ids))))
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
        lag_rows.append(f"| {name} | " + " | ".join(lag) + " |")
    print("\n| turning drive, online: RTE / RRE / drift | " + " | ".join(OPTIONS) + " |")
    print("|---" * (len(OPTIONS) + 1) + "|")
    print("\n".join(rows))
    print("\n| turning drive, fixed-lag: RTE / RRE / drift | outputs: estimate | outputs: chained |")
    print("|---|---|---|")
    print("\n".join(lag_rows))


def main() -> None:
    original = graph.smoother.SlidingWindowSmoother
    graph.smoother.SlidingWindowSmoother = Recorder  # fuse_frames builds its smoother from here
    try:
        straight()
        turning()
    finally:
        graph.smoother.SlidingWindowSmoother = original


if __name__ == "__main__":
    main()
