"""Trailing ``key=value`` overrides of `bevfg run` and `bevfg batch`: run options or graph config values.

A key names a run option (a field of :class:`bevfg.pipeline.run.RunOptions` but
``graph_overrides``: ``stride=2``, ``wheel=auto``, ``graph=wheel``) or, with a ``graph.`` prefix or
when it is no run option, a value of the graph config (``window=30``, ``graph.visual.kernel=cauchy``;
dotted for sections). Values are YAML (``end=null``, ``lengths=[50,100]``). A key that is neither is
an error that names it and the valid keys, raised before any sequence is opened.
"""

from __future__ import annotations

from dataclasses import fields

from bevfg.config import from_dict, parse_overrides
from bevfg.errors import BevfgError, ConfigError
from bevfg.pipeline.run import RunOptions

#: The run options a ``key=value`` override can set (as the flags of `bevfg run`).
RUN_OPTION_KEYS: tuple[str, ...] = tuple(f.name for f in fields(RunOptions) if f.name != "graph_overrides")


def split_overrides(overrides: list[str]) -> tuple[dict, list[str]]:
    """``key=value`` strings -> (run options {name: value}, graph config overrides ``key=value``)."""
    run, graph = {}, []
    for item, (keys, value) in zip(overrides, parse_overrides(overrides), strict=True):
        if keys[0] == "graph" and len(keys) > 1:
            graph.append(item.split("=", 1)[0].strip()[len("graph.") :] + "=" + item.split("=", 1)[1])
        elif len(keys) == 1 and keys[0] in RUN_OPTION_KEYS:
            run[keys[0]] = value
        else:
            graph.append(item)
    return run, graph


def apply_run_overrides(opts: RunOptions, overrides: list[str]) -> RunOptions:
    """``opts`` with ``key=value`` overrides applied; their graph part checked against the graph config.

    Raises ConfigError for a key that is neither a run option nor a graph config key (naming both
    lists), or for a value of the wrong type.
    """
    from graph.config import load_graph_config

    if not overrides:
        return opts
    run, graph = split_overrides(list(overrides))
    data = {f.name: getattr(opts, f.name) for f in fields(RunOptions)}
    data.update(run)
    data["graph_overrides"] = (*opts.graph_overrides, *graph)
    new = from_dict(RunOptions, data, "override")
    try:
        load_graph_config(new.graph, new.graph_overrides)
    except BevfgError as e:
        bad = [g.split("=", 1)[0] for g in graph if f"{g.split('=', 1)[0].split('.')[-1]!r}" in str(e)]
        if bad and "unknown key" in str(e):
            raise ConfigError(
                f"unknown override key {bad[0]!r}: not a run option ({', '.join(RUN_OPTION_KEYS)}) "
                f"nor a value of the graph config {new.graph!r}: {e}"
            ) from None
        raise
    return new
