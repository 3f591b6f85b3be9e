"""Frozen dataclass configs loaded from YAML with strict keys and ``key=value`` overrides.

Each part of the system declares its settings as a frozen dataclass with commented
defaults (units!). This module turns YAML into those dataclasses:

- an unknown or misspelt key is an error that names it, where it was found and the
  keys that are allowed;
- values are checked against the field types (int, float, bool, str, Enum, tuples,
  lists, dicts, Optional, nested dataclasses);
- ``key=value`` overrides (dotted keys for nested sections, values parsed as YAML)
  apply on top of the file;
- :func:`save_config` writes the resolved config (to be stored beside every output).

Example::

    @dataclass(frozen=True)
    class GridConfig:
        cell: float = 0.4   # BEV cell size, metres
        size: tuple[int, int] = (128, 128)  # rows, cols

    cfg = load_config(GridConfig, "configs/grid.yaml", ["cell=0.2"])
"""

from __future__ import annotations

import dataclasses
import enum
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from bevfg.errors import ConfigError, InputFileError, require_file
from bevfg.io.atomic import atomic_write_text

C = TypeVar("C")

__all__ = [
    "apply_overrides",
    "from_dict",
    "load_config",
    "load_yaml",
    "parse_overrides",
    "save_config",
    "to_dict",
]


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping (an empty file is an empty mapping)."""
    path = require_file(path, "YAML config")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise InputFileError(path, f"invalid YAML: {getattr(e, 'problem', e)}", line) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputFileError(path, f"top level must be a mapping, got {type(data).__name__}")
    return data


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check/convert one YAML value against a type annotation (``where`` names it in errors)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        return _convert_union(value, typing.get_args(tp), where)
    if dataclasses.is_dataclass(tp):
        return value if isinstance(value, tp) else from_dict(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return _convert_enum(value, tp, where)
    if origin is typing.Literal:
        args = typing.get_args(tp)
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if origin in (tuple, list):
        return _convert_sequence(value, origin, typing.get_args(tp), where)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        kt, vt = typing.get_args(tp) or (Any, Any)
        return {_convert(k, kt, where): _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    return _convert_scalar(value, tp, where)


def _convert_union(value: Any, args: tuple, where: str) -> Any:
    """``X | Y | None``: None if allowed, else the first member type that accepts the value."""
    if value is None and type(None) in args:
        return None
    errors = []
    for a in args:
        if a is type(None):
            continue
        try:
            return _convert(value, a, where)
        except ConfigError as e:
            errors.append(str(e))
    raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} matches none of {args}")


def _convert_enum(value: Any, tp: type[enum.Enum], where: str) -> enum.Enum:
    """An Enum member, or its value (as YAML writes it)."""
    if isinstance(value, tp):
        return value
    try:
        return tp(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in tp)
        raise ConfigError(f"{where}: {value!r} is not one of {allowed}") from None


def _convert_sequence(value: Any, origin: type, args: tuple, where: str) -> tuple | list:
    """``tuple[A, B]`` (fixed length), ``tuple[A, ...]`` or ``list[A]`` from a YAML list."""
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        items = [_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))]
    else:
        a = args[0] if args else Any
        items = [_convert(v, a, f"{where}[{i}]") for i, v in enumerate(value)]
    return tuple(items) if origin is tuple else items


#: A number in exponent notation without a decimal point ("2e-4", "-1E+3"), which YAML 1.1 (PyYAML)
#: reads as a string.
_YAML11_FLOAT = re.compile(r"[-+]?[0-9]+[eE][-+]?[0-9]+")


def _convert_scalar(value: Any, tp: Any, where: str) -> Any:
    """bool, int, float (an int is accepted), str, Path; other classes by isinstance."""
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and _YAML11_FLOAT.fullmatch(value.strip()):
            return float(value)  # "2e-4": YAML 1.1 reads an exponent without a dot as a string
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is Path:
        return Path(value)
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


def from_dict(cls: type[C], data: dict | None, where: str | None = None) -> C:
    """Build the frozen dataclass ``cls`` from a mapping, strictly.

    Missing keys take the field defaults; unknown keys raise ConfigError naming the key.
    """
    where = where or cls.__name__
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of {cls.__name__} settings, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} for {cls.__name__} (allowed: {', '.join(sorted(fields))})"
        )
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None


def to_dict(cfg: Any) -> Any:
    """A dataclass config as plain YAML-ready data (Enums by value, tuples as lists)."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, enum.Enum):
        return cfg.value
    if isinstance(cfg, tuple | list):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    return cfg


def parse_overrides(overrides: typing.Iterable[str]) -> list[tuple[list[str], Any]]:
    """``["a.b=3", "name=x"]`` -> ``[(["a", "b"], 3), (["name"], "x")]`` (values as YAML)."""
    out = []
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"override {item!r} is not of the form key=value")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            value = raw
        out.append((key.split("."), value))
    return out


def apply_overrides(data: dict, overrides: typing.Iterable[str]) -> dict:
    """Return a copy of ``data`` with ``key=value`` overrides applied (dotted keys)."""
    import copy

    data = copy.deepcopy(data)
    for keys, value in parse_overrides(overrides):
        node = data
        for k in keys[:-1]:
            nxt = node.get(k)
            if nxt is None:
                nxt = node[k] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"override {'.'.join(keys)}: {k!r} is not a section")
            node = nxt
        node[keys[-1]] = value
    return data


def load_config(cls: type[C], path: str | Path | None = None, overrides: typing.Iterable[str] = ()) -> C:
    """Load ``cls`` from a YAML file (or defaults when ``path`` is None) plus overrides."""
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides)
    where = str(path) if path is not None else cls.__name__
    try:
        return from_dict(cls, data, where)
    except ConfigError as e:
        if path is not None and str(e).startswith(where):
            raise
        raise ConfigError(f"{where}: {e}") from None


def save_config(cfg: Any, path: str | Path) -> Path:
    """Write the resolved config as YAML (atomic)."""
    text = yaml.safe_dump(to_dict(cfg), sort_keys=False, default_flow_style=None)
    return atomic_write_text(path, text)
