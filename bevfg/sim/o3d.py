"""Open3D for the renderer, imported without loading its Plotly/Dash web viewer.

``import open3d`` imports ``open3d.visualization.draw_plotly``, which imports Plotly and Dash:
about 40 % of Open3D's import time (0.5-1.2 s of single-threaded start-up, measured in
``docs/sim.md``) for a viewer the simulator never uses. Imported through this module, Open3D
gets a stand-in for that one submodule: its three names that ``open3d.visualization`` binds
(``get_plotly_fig``, ``draw_plotly``, ``draw_plotly_server``) import the real module on their
first call, and any other attribute of the stand-in does the same, so the viewer still works
for whoever uses it. Where Open3D is already imported, nothing is changed.

Usage: ``from bevfg.sim.o3d import o3c, o3d`` (``open3d`` and ``open3d.core``).
"""

from __future__ import annotations

import importlib
import sys
import types

_PLOTLY = "open3d.visualization.draw_plotly"
_BOUND = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")  # what open3d.visualization imports from it


def _real_plotly() -> types.ModuleType:
    """The real ``open3d.visualization.draw_plotly``, imported now if the stand-in holds its place."""
    if isinstance(sys.modules.get(_PLOTLY), _DeferredPlotly):
        del sys.modules[_PLOTLY]
    real = importlib.import_module(_PLOTLY)
    vis = sys.modules["open3d.visualization"]
    for name in _BOUND:
        setattr(vis, name, getattr(real, name))
    return real


def _forward(name: str):
    def call(*args, **kwargs):
        return getattr(_real_plotly(), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    return call


class _DeferredPlotly(types.ModuleType):
    """Stands in for ``open3d.visualization.draw_plotly`` until it is used."""

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_real_plotly(), name)


def _import_open3d() -> tuple[types.ModuleType, types.ModuleType]:
    """(open3d, open3d.core), the Plotly viewer deferred when Open3D is imported here first."""
    if "open3d" not in sys.modules and _PLOTLY not in sys.modules:
        stand_in = _DeferredPlotly(_PLOTLY, "deferred by bevfg.sim.o3d: imported on first use")
        for name in _BOUND:
            setattr(stand_in, name, _forward(name))
        sys.modules[_PLOTLY] = stand_in
    o3d = importlib.import_module("open3d")
    return o3d, importlib.import_module("open3d.core")


o3d, o3c = _import_open3d()
