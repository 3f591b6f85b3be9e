"""Trailing ``key=value`` overrides of `bevfg run`, `bevfg batch` and `bevfg fuse`: options or graph config values.

A key names an option of the command (a field of :class:`bevfg.pipeline.run.RunOptions` for
`run`/`batch`, of :class:`bevfg.pipeline.fuse.FuseOptions` for `fuse`, but ``graph_overrides``:
``stride=2``, ``wheel=auto``, ``graph=wheel``) or, with a ``graph.`` prefix or when it is no
option, a value of the graph config (``window=30``, ``graph.visual.kernel=cauchy``; dotted for
sections). Values are YAML (``end=null``, ``lengths=[50,100]``). A key that is neither is an
error that names it and the valid keys, raised before any input is opened.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from typing import TypeVar

from bevfg.config import from_dict, parse_overrides
from bevfg.errors import BevfgError, ConfigError
from bevfg.pipeline.fuse import FuseOptions
from bevfg.pipeline.run import RunOptions

_Opts = TypeVar("_Opts", RunOptions, FuseOptions)


def option_keys(cls: type) -> tuple[str, ...]:
    """The options of ``cls`` (RunOptions, FuseOptions) a ``key=value`` override can set."""
    return tuple(f.name for f in fields(cls) if f.name != "graph_overrides")


#: The run options a ``key=value`` override can set (as the flags of `bevfg run`).
RUN_OPTION_KEYS: tuple[str, ...] = option_keys(RunOptions)
#: The fuse options a ``key=value`` override can set (as the flags of `bevfg fuse`).
FUSE_OPTION_KEYS: tuple[str, ...] = option_keys(FuseOptions)
_WHAT = {RunOptions: "a run option", FuseOptions: "a fuse option"}


def add_overrides_argument(
    parser: argparse.ArgumentParser, cls: type = RunOptions, example: str = "visual.kernel=cauchy"
) -> None:
    """The trailing ``key=value`` overrides of a command whose options are ``cls`` (RunOptions, FuseOptions)."""
    keys = option_keys(cls)
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help=f"overrides: {_WHAT[cls]} (" + ", ".join(keys) + ", as the flags) or a graph config value "
        f"(graph.KEY, or a bare KEY that is no {_WHAT[cls][2:]}; dotted for sections, e.g. window=30 {example})",
    )


def split_overrides(overrides: list[str], keys: tuple[str, ...] = RUN_OPTION_KEYS) -> tuple[dict, list[str]]:
    """``key=value`` strings -> (options {name: value} among ``keys``, graph config overrides ``key=value``)."""
    run, graph = {}, []
    for item, (parts, value) in zip(overrides, parse_overrides(overrides), strict=True):
        if parts[0] == "graph" and len(parts) > 1:
            graph.append(item.split("=", 1)[0].strip()[len("graph.") :] + "=" + item.split("=", 1)[1])
        elif len(parts) == 1 and parts[0] in keys:
            run[parts[0]] = value
        else:
            graph.append(item)
    return run, graph


def apply_option_overrides(opts: _Opts, overrides: list[str]) -> _Opts:
    """``opts`` (RunOptions or FuseOptions) with ``key=value`` overrides applied; their graph part
    checked against the graph config.

    Raises ConfigError for a key that is neither an option nor a graph config key (naming both
    lists), or for a value of the wrong type.
    """
    from graph.config import load_graph_config

    if not overrides:
        return opts
    cls = type(opts)
    keys = option_keys(cls)
    run, graph = split_overrides(list(overrides), keys)
    data = {f.name: getattr(opts, f.name) for f in fields(cls)}
    data.update(run)
    data["graph_overrides"] = (*opts.graph_overrides, *graph)
    new = from_dict(cls, data, "override")
    try:
        load_graph_config(new.graph, new.graph_overrides)
    except BevfgError as e:
        keys_of = [g.split("=", 1)[0].strip() for g in graph]
        bad = [k for k in keys_of if any(repr(part) in str(e) for part in k.split("."))]
        if bad and "unknown key" in str(e):
            raise ConfigError(
                f"unknown override key {bad[0]!r}: not {_WHAT[cls]} ({', '.join(keys)}) "
                f"nor a value of the graph config {new.graph!r}: {e}"
            ) from None
        raise
    return new


def apply_run_overrides(opts: RunOptions, overrides: list[str]) -> RunOptions:
    """:func:`apply_option_overrides` for the run options of `bevfg run` and `bevfg batch`."""
    return apply_option_overrides(opts, overrides)
