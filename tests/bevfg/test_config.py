"""Strict YAML configs: unknown keys, types, overrides, saving the resolved config."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import pytest

from bevfg.config import apply_overrides, from_dict, load_config, save_config, to_dict
from bevfg.errors import ConfigError, InputFileError


class Kernel(enum.Enum):
    HUBER = "huber"
    CAUCHY = "cauchy"


@dataclass(frozen=True)
class Grid:
    cell: float = 0.4  # metres
    size: tuple[int, int] = (128, 128)


@dataclass(frozen=True)
class Model:
    name: str = "cpu"
    grid: Grid = field(default_factory=Grid)
    kernel: Kernel = Kernel.HUBER
    use_wheel: bool = False
    window: int = 20
    scale: float | None = None


def test_defaults_and_nested(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("name: paper\ngrid:\n  cell: 0.2\nkernel: cauchy\n")
    cfg = load_config(Model, p)
    assert cfg == Model(name="paper", grid=Grid(cell=0.2), kernel=Kernel.CAUCHY)
    with pytest.raises(AttributeError):
        cfg.name = "x"  # frozen


def test_unknown_key_is_named(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("grid:\n  cel: 0.2\n")
    with pytest.raises(ConfigError, match=r"m\.yaml\.grid: unknown key 'cel' for Grid \(allowed: cell, size\)"):
        load_config(Model, p)


def test_type_errors():
    with pytest.raises(ConfigError, match=r"Model\.window: expected an integer"):
        from_dict(Model, {"window": "twenty"})
    with pytest.raises(ConfigError, match=r"Model\.use_wheel: expected true/false"):
        from_dict(Model, {"use_wheel": 1})
    with pytest.raises(ConfigError, match=r"Model\.kernel: 'l2' is not one of 'huber', 'cauchy'"):
        from_dict(Model, {"kernel": "l2"})
    with pytest.raises(ConfigError, match=r"size: expected 2 values"):
        from_dict(Model, {"grid": {"size": [1, 2, 3]}})
    assert from_dict(Model, {"grid": {"cell": 1}}).grid.cell == 1.0  # int accepted as float
    assert from_dict(Model, {"scale": None}).scale is None


def test_overrides(tmp_path):
    cfg = load_config(Model, None, ["grid.cell=0.8", "kernel=cauchy", "window=5", "name=x=y"])
    assert cfg.grid.cell == 0.8 and cfg.kernel is Kernel.CAUCHY and cfg.window == 5 and cfg.name == "x=y"
    with pytest.raises(ConfigError, match="unknown key 'windw'"):
        load_config(Model, None, ["windw=3"])
    with pytest.raises(ConfigError, match="not of the form key=value"):
        apply_overrides({}, ["window"])
    with pytest.raises(ConfigError, match="'name' is not a section"):
        apply_overrides({"name": "a"}, ["name.x=1"])


def test_save_round_trip(tmp_path):
    cfg = Model(name="z", grid=Grid(0.2, (64, 32)), kernel=Kernel.CAUCHY, scale=1.5)
    path = save_config(cfg, tmp_path / "out" / "config.yaml")
    assert load_config(Model, path) == cfg
    assert to_dict(cfg)["grid"]["size"] == [64, 32]


def test_bad_yaml_names_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("a: 1\nb: [1, 2\n")
    with pytest.raises(InputFileError, match=r"bad\.yaml"):
        load_config(Model, p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(InputFileError, match="top level must be a mapping"):
        load_config(Model, p)


def test_exponent_without_a_dot_is_a_number(tmp_path):
    # PyYAML (YAML 1.1) reads "2e-4" as a string; a float field takes it as the number it is.
    p = tmp_path / "m.yaml"
    p.write_text("grid:\n  cell: 5e-2\nscale: 1E+3\n")
    cfg = load_config(Model, p, ["grid.cell=2e-4"])
    assert cfg.grid.cell == pytest.approx(2e-4) and isinstance(cfg.grid.cell, float)
    assert load_config(Model, p).grid.cell == pytest.approx(0.05)
    assert load_config(Model, p).scale == pytest.approx(1000.0)
    with pytest.raises(ConfigError, match="expected a number"):
        load_config(Model, None, ["grid.cell=2e"])
    with pytest.raises(ConfigError, match="expected an integer"):
        load_config(Model, None, ["window=2e3"])  # an integer field stays strict
    assert load_config(Model, None, ["name=1e5"]).name == "1e5"  # a string field keeps the text
