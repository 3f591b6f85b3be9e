"""GraphConfig loading: named configs, overrides, strict keys, value checks."""

from __future__ import annotations

import dataclasses

import pytest

from bevfg.errors import ConfigError
from graph.config import CONFIG_DIR, BiasModel, GraphConfig, OutputModel, RobustKernel, SmootherKind, load_graph_config


@pytest.mark.parametrize("name", ["default", "wheel", "wheel_gyro", "no_kernel"])
def test_named_configs_load(name):
    cfg = load_graph_config(name)
    assert isinstance(cfg, GraphConfig)
    assert cfg.window == 20 and cfg.max_visual_edges == 3
    assert cfg.sensors.visual


def test_named_configs_differ_where_they_should():
    assert not load_graph_config("default").sensors.wheel
    assert load_graph_config("wheel").sensors.wheel and not load_graph_config("wheel").sensors.gyro
    g = load_graph_config("wheel_gyro")
    assert g.sensors.wheel and g.sensors.gyro and g.gyro.bias_model is BiasModel.STATE
    assert load_graph_config("no_kernel").visual.kernel is RobustKernel.NONE
    assert load_graph_config("default").visual.kernel is not RobustKernel.NONE


def test_dataclass_defaults_are_the_shipped_configs():
    """GraphConfig() in Python gives what the shipped YAML files give, but for what each one is for."""
    base = GraphConfig()
    assert load_graph_config("default") == base
    wheel, wheel_gyro = load_graph_config("wheel"), load_graph_config("wheel_gyro")
    assert wheel.wheel == base.wheel and wheel.gyro == base.gyro
    assert dataclasses.replace(wheel, sensors=base.sensors) == base
    # With the gyro on, the wheel's yaw is left to the gyro, and its bias state needs the
    # chained outputs (its two differences).
    assert wheel_gyro.gyro == base.gyro and wheel_gyro.wheel.sigma_yaw_per_m == 0.1
    assert dataclasses.replace(wheel_gyro.wheel, sigma_yaw_per_m=base.wheel.sigma_yaw_per_m) == base.wheel
    assert base.outputs is OutputModel.ESTIMATE and wheel_gyro.outputs is OutputModel.CHAINED
    assert dataclasses.replace(wheel_gyro, wheel=base.wheel, sensors=base.sensors, outputs=base.outputs) == base
    no_kernel = load_graph_config("no_kernel")
    assert dataclasses.replace(no_kernel, visual=base.visual) == base
    assert no_kernel.visual == dataclasses.replace(base.visual, kernel=RobustKernel.NONE)


def test_path_and_overrides():
    cfg = load_graph_config(CONFIG_DIR / "default.yaml", ["window=7", "visual.kernel=cauchy", "smoother=batch"])
    assert cfg.window == 7 and cfg.visual.kernel is RobustKernel.CAUCHY and cfg.smoother is SmootherKind.BATCH


@pytest.mark.parametrize(
    "override, needle",
    [
        ("windw=3", "windw"),
        ("visual.kernl=huber", "kernl"),
        ("window=1", "window"),
        ("visual.kernel=tukey", "tukey"),
        ("max_visual_edges=0", "max_visual_edges"),
        ("prior_sigma=[0, 1, 1]", "prior_sigma"),
        ("gyro.bias_random_walk=0", "bias"),
    ],
)
def test_bad_values_name_the_problem(override, needle):
    with pytest.raises(ConfigError, match=needle):
        load_graph_config("default", [override])


def test_unknown_name_lists_the_available_ones():
    with pytest.raises(ConfigError, match="wheel_gyro"):
        load_graph_config("no_such_config")
