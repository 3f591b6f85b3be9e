"""Front ends behind one interface (ARCHITECTURE.md): image in, relative poses out.

A front end turns each frame into a :class:`FrameCode` once (``encode``) and any two codes
into a :class:`bevfg.types.RelativePose` (``match``), so the pipeline can pair a frame
with several others without recomputing it. Each declares ``metric_scale`` (are its
translations in metres?) and ``has_covariance`` (does ``match`` fill ``cov``?). A front end
with ``needs_attitude`` true (a levelled network, ``ipm-level``) takes ``encode(..., attitude=(pitch, roll))``;
one with ``takes_prior`` true (``bev-dwpvo-ground``) takes ``match(..., prior=T_ij)``, the pipeline's
prediction of the motion (from its online poses and the consecutive edge) for its skip edges.

Implementations are registered by name in :data:`FRONTENDS` and built with
:func:`make_frontend`; modules are imported only when used (torch is not imported by a
baseline that does not need it).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from bevfg.errors import BevfgError
from bevfg.types import Camera, RelativePose


@dataclass(frozen=True)
class FrameCode:
    """What a front end keeps of one frame: its index, time and opaque payload."""

    k: int
    t: float
    data: Any


@runtime_checkable
class FrontEnd(Protocol):
    name: str
    metric_scale: bool
    has_covariance: bool

    def encode(self, image: np.ndarray, k: int, t: float) -> FrameCode:
        """Encode one (H, W, 3) uint8 RGB image of frame k at time t (seconds)."""
        ...

    def match(self, code_i: FrameCode, code_j: FrameCode) -> RelativePose:
        """Relative pose T_ij (pose of frame j seen from frame i) with covariance if any."""
        ...


#: name -> (module, class). Each class is built as ``cls(camera=..., **options)``.
FRONTENDS: dict[str, tuple[str, str]] = {
    "bev-dwpvo": ("bevfg.frontends.network", "NetworkFrontEnd"),
    "bev-regress": ("bevfg.frontends.network", "RegressFrontEnd"),
    "bev-dwpvo-ground": ("bevfg.frontends.network", "GroundRefinedFrontEnd"),
    "ipm": ("bevfg.frontends.ipm", "IpmFrontEnd"),
    "ipm-level": ("bevfg.frontends.ipm", "LevelledIpmFrontEnd"),
    "classic": ("bevfg.frontends.classic", "ClassicFrontEnd"),
}

#: Front ends that load a trained model (they take ``model=`` and ``backend=`` options).
LEARNED = frozenset({"bev-dwpvo", "bev-regress", "bev-dwpvo-ground"})


def make_frontend(name: str, camera: Camera, **options) -> FrontEnd:
    """Build the front end registered as ``name`` for images of ``camera``."""
    if name not in FRONTENDS:
        raise BevfgError(f"unknown front end {name!r} (choose from {', '.join(FRONTENDS)})")
    module, cls = FRONTENDS[name]
    if name not in LEARNED:
        options = {k: v for k, v in options.items() if k not in ("model", "backend")}
    return getattr(importlib.import_module(module), cls)(camera=camera, **options)
