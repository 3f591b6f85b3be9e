"""How long the simulator's albedo helper start-up blocks the renderer's caller, and when it is ready.

Builds a default 640x192 world with one core (no helpers), then starts one helper with that
world and sends it an empty request. Prints the seconds the constructor blocked the caller
and the seconds until the helper answered. Run against two checkouts, alternated, to compare:

    PYTHONPATH=. .venv/bin/python experiments/diagnoses/sim_helper_startup.py new
    (cd /tmp/old && PYTHONPATH=. python /path/to/this/file old)   # git archive OLD bevfg configs | tar -x -C /tmp/old
"""

from __future__ import annotations

import sys
import time

if __name__ == "__main__":
    from bevfg.sim import load_sim_config
    from bevfg.sim import sequence as S
    from bevfg.sim.workers import AlbedoWorkers

    cfg = load_sim_config(None, ["frames=60"])
    sim = S.prepare(cfg, 3000, nthreads=1)  # no helpers yet
    t0 = time.perf_counter()
    w = AlbedoWorkers(sim.world, 1, len(sim.renderer.dirs_cam))
    t1 = time.perf_counter()
    w._counter.value = 10**9  # nothing to take: the answer comes as soon as the helper is ready
    if hasattr(w, "_world_sent"):
        w._world_sent()
    for c in w._conns:
        c.send([0, 1])
    w._reply(0)
    t2 = time.perf_counter()
    label = sys.argv[1] if len(sys.argv) > 1 else "this code"
    print(f"{label}: constructor blocks {t1 - t0:.2f} s, helper ready after {t2 - t0:.2f} s")
    w.close()
    sim.renderer.close()
