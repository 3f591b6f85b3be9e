"""The simulator: procedural city, kinematic vehicle, ray-cast camera, wheel/IMU logs.

Public API::

    cfg = load_sim_config("configs/sim/default.yaml", ["frames=50"])
    simulate(cfg, "data/sim", "00", seed=1234)   # -> Path of sequences/00
    render_preset("train", "data/sim")           # resumable, skips finished sequences

See ``docs/sim.md`` for the output layout and the models.
"""

from bevfg.sim.config import SIM_VERSION, PresetConfig, SimConfig
from bevfg.sim.sequence import (
    GT_COLUMNS,
    PRESETS,
    is_complete,
    load_preset,
    load_sim_config,
    make_camera,
    prepare,
    preset_sequences,
    render_preset,
    simulate,
)

__all__ = [
    "GT_COLUMNS",
    "PRESETS",
    "SIM_VERSION",
    "PresetConfig",
    "SimConfig",
    "is_complete",
    "load_preset",
    "load_sim_config",
    "make_camera",
    "prepare",
    "preset_sequences",
    "render_preset",
    "simulate",
]
