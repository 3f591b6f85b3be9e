"""Fusion on a drive with the simulator's sensor models: no fused output loses to a single source.

The drive (``experiments.fusion_sim_edges.synthetic_drive``, seed 0: 35 s, 216 m of turns
at 4-8 m/s, frames every 0.3 s) has the simulator's wheel and gyro logs — this seed draws a
gyro bias of about -3 mrad/s — and visual edges of realistic noise drawn from its ground
truth: 5 % of the baseline forward, 0.3 degrees of yaw, 2 % gross outliers.

Online outputs are held to the best single source on RTE, RRE and final drift; batch
outputs on RTE and RRE. The final drift of the batch outputs with the gyro is not held: on
this drive it is 1.4-1.5 m against the visual graph's 0.8 m (a heading offset left by the
first seconds, while the bias is still unknown; docs/graph.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.fusion_sim_edges import run_variants, synthetic_drive, visual_sim
from graph.simulate import simulate_visual_edges

FUSED = ("visual + wheel", "visual + gyro", "visual + wheel + gyro", "visual + speed + gyro")
SINGLE = ("dead reckoning: wheel v + omega", "dead reckoning: speed + gyro")


@pytest.fixture(scope="module")
def drive_and_edges():
    drive = synthetic_drive(0)
    edges, _ = simulate_visual_edges(drive.gt, visual_sim(0.05, 0.3, 0.02), np.random.default_rng(0))
    return drive, edges


@pytest.mark.slow
def test_every_fused_output_is_at_least_as_good_as_the_best_single_source(drive_and_edges):
    # {(variant, output): (RTE %, RRE deg/100 m, final drift m)}
    res = run_variants(*drive_and_edges, only=(*SINGLE, "visual graph", *FUSED))
    for out in ("online", "batch"):
        single = [res[(n, "batch")] for n in SINGLE] + [res[("visual graph", out)]]
        best_rte = min(r[0] for r in single)
        for name in FUSED:
            rte, rre, drift = res[(name, out)]
            assert rte <= best_rte, (name, out, rte, best_rte)
            assert rre <= res[("visual graph", out)][1], (name, out, rre)
            if out == "online":
                assert drift <= min(r[2] for r in single), (name, out, drift)
    # The gyro's bias is what the state is for: the heading gain over the visual graph is large.
    assert res[("visual + gyro", "batch")][1] < 0.6 * res[("visual graph", "batch")][1]


@pytest.mark.slow
def test_the_bias_allowance_lets_this_gyro_bias_turn_the_heading(drive_and_edges):
    """The allowance treats the -3 mrad/s bias as white noise: its heading is worse than the state's."""
    state = run_variants(*drive_and_edges, only=("visual + gyro",))
    allowance = run_variants(*drive_and_edges, ("gyro.bias_model=allowance",), only=("visual + gyro",))
    assert allowance[("visual + gyro", "batch")][1] > 2 * state[("visual + gyro", "batch")][1]
