"""The simulator: procedural city, kinematic vehicle, ray-cast camera, wheel/IMU logs.

Public API::

    cfg = load_sim_config("configs/sim/default.yaml", ["frames=50"])
    simulate(cfg, "data/sim", "00", seed=1234)   # -> Path of sequences/00
    render_preset("train", "data/sim")           # resumable, skips finished sequences

See ``docs/sim.md`` for the output layout and the models.
"""

from bevfg.sim.config import SIM_VERSION, PresetConfig, SimConfig

# The rest comes from bevfg.sim.sequence, imported on first use: the renderer's albedo helper
# processes import bevfg.sim.workers, and importing this package must not pull Open3D and
# OpenCV into each of them (about 3 CPU s per helper, spent beside the world's construction).
_FROM_SEQUENCE = (
    "GT_COLUMNS",
    "PRESETS",
    "is_complete",
    "load_preset",
    "load_sim_config",
    "make_camera",
    "prepare",
    "preset_sequences",
    "render_preset",
    "simulate",
)


def __getattr__(name: str):
    if name in _FROM_SEQUENCE:
        from bevfg.sim import sequence

        return getattr(sequence, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["SIM_VERSION", "PresetConfig", "SimConfig", *_FROM_SEQUENCE]
