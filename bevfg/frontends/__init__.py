"""Front ends behind one interface (docs/architecture.md): image in, relative poses out.

A front end turns each frame into a :class:`FrameCode` once (``encode``) and any two codes
into a :class:`bevfg.types.RelativePose` (``match``), so the pipeline can pair a frame with
several others without recomputing it. Every front end subclasses :class:`FrontEnd` and
declares what it can do in its fields; the pipeline reads those and nothing else, and calls
``encode(image, k, t, attitude=...)`` and ``match(code_i, code_j, prior=...)`` in that one form.

Implementations are registered by name in :data:`FRONTENDS` (:func:`register_frontend`) and
built with :func:`make_frontend`; modules are imported only when used (torch is not imported by
a baseline that does not need it). docs/pipeline.md, "Adding a front end", walks through one.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bevfg.errors import BevfgError
from bevfg.types import Camera, RelativePose

__all__ = ["FRONTENDS", "FrameCode", "FrontEnd", "make_frontend", "register_frontend"]


@dataclass(frozen=True)
class FrameCode:
    """What a front end keeps of one frame: its index, time and opaque payload."""

    k: int
    t: float
    data: Any


class FrontEnd(ABC):
    """The front-end contract: declared capabilities, ``encode`` and ``match``.

    Class attributes are the declarations (an instance may set its own where they depend on its
    model, e.g. ``needs_attitude`` from a network config):

    - ``name``: the registry name; ``description``: one line for ``--help`` and docs.
    - ``metric_scale``: translations are in metres (else the evaluation scales by the first 10 m).
    - ``has_covariance``: ``match`` fills ``RelativePose.cov``.
    - ``needs_attitude``: ``encode`` needs the body's (pitch, roll), radians (the pipeline
      integrates them from a three-axis gyro); others get ``attitude=None``.
    - ``takes_prior``: ``match`` uses ``prior``, the pipeline's prediction of T_ij for a skip edge
      (from its online poses and the consecutive edge); others get ``prior=None``.
    - ``recommended_stride``: frame stride the front end is meant to run at (``--stride 0``).
    - ``max_baseline_m``: the longest motion it can match, metres (None = no limit); the odometry
      loop does not ask for skip edges predicted longer.
    - ``takes_model``: built with ``model=`` and ``backend=`` (a learned front end).
    """

    name: ClassVar[str]
    description: ClassVar[str]
    metric_scale: bool = True
    has_covariance: bool = True
    needs_attitude: bool = False
    takes_prior: bool = False
    recommended_stride: int = 1
    max_baseline_m: float | None = None
    takes_model: ClassVar[bool] = False

    @abstractmethod
    def encode(self, image: np.ndarray, k: int, t: float, attitude: np.ndarray | None = None) -> FrameCode:
        """Encode one (H, W, 3) uint8 RGB image of frame k at time t (seconds).

        ``attitude``: (2,) the body's (pitch, roll) in radians, given exactly when ``needs_attitude``.
        """

    @abstractmethod
    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """Relative pose T_ij (pose of frame j seen from frame i); never raises on image content.

        ``prior``: (3, 3) a guess of T_ij, given only to a front end with ``takes_prior``. A failed
        match has ``ok`` False and ``failure`` set; ``cov`` is filled when ``has_covariance``.
        """

    def describe(self) -> dict:
        """What the run records of this front end (``metrics.json``, ``report.md``)."""
        return {"name": self.name}

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: Path) -> Path | None:
        """Draw the correspondences of a pair into ``path``; None where the front end draws nothing."""
        return None

    def figure_codes(self, code_i: FrameCode, code_j: FrameCode) -> tuple[FrameCode, FrameCode]:
        """Codes from which :meth:`plot_matches` draws this pair later, as small as the front end makes them.

        A run keeps them until its plots, while its window's codes come and go. Default: the codes.
        """
        return code_i, code_j

    def release_memory(self) -> None:
        """Give back memory that encoding keeps between frames (a run calls it after its last frame).

        ``encode`` and ``match`` keep working afterwards. Nothing to give back by default.
        """
        return None

    def check_attitude(self, attitude) -> None:
        """Raise a clear error when ``attitude`` is missing for, or given to, this front end."""
        if self.needs_attitude and attitude is None:
            raise BevfgError(f"{self.name}: encode needs attitude=(pitch, roll), radians (the body's, from a gyro)")
        if not self.needs_attitude and attitude is not None:
            raise BevfgError(f"{self.name}: takes images only (needs_attitude is false); got an attitude")


#: name -> (module, class). Each class is built as ``cls(camera=..., **options)``.
FRONTENDS: dict[str, tuple[str, str]] = {
    "bev-dwpvo": ("bevfg.frontends.network", "NetworkFrontEnd"),
    "bev-regress": ("bevfg.frontends.network", "RegressFrontEnd"),
    "bev-dwpvo-ground": ("bevfg.frontends.ground_refined", "GroundRefinedFrontEnd"),
    "ipm": ("bevfg.frontends.ipm", "IpmFrontEnd"),
    "ipm-level": ("bevfg.frontends.ipm", "LevelledIpmFrontEnd"),
    "classic": ("bevfg.frontends.classic", "ClassicFrontEnd"),
    "mono-ground": ("bevfg.frontends.mono_ground", "MonoGroundFrontEnd"),
}


def register_frontend(name: str, module: str, cls: str) -> None:
    """Register the :class:`FrontEnd` subclass ``module.cls`` as ``name`` (imported when first built)."""
    if name in FRONTENDS and FRONTENDS[name] != (module, cls):
        raise BevfgError(f"front end {name!r} is already registered as {'.'.join(FRONTENDS[name])}")
    FRONTENDS[name] = (module, cls)


def frontend_class(name: str) -> type[FrontEnd]:
    """The class registered as ``name`` (imports its module)."""
    if name not in FRONTENDS:
        raise BevfgError(f"unknown front end {name!r} (choose from {', '.join(FRONTENDS)})")
    module, cls_name = FRONTENDS[name]
    cls = getattr(importlib.import_module(module), cls_name)
    if not (isinstance(cls, type) and issubclass(cls, FrontEnd)):
        raise BevfgError(f"front end {name!r}: {module}.{cls_name} is not a bevfg.frontends.FrontEnd")
    return cls


def make_frontend(name: str, camera: Camera, **options) -> FrontEnd:
    """Build the front end registered as ``name`` for images of ``camera``.

    ``model`` and ``backend`` are dropped for a front end that does not take a model (what
    ``bevfg run`` passes to every front end).
    """
    cls = frontend_class(name)
    if not cls.takes_model:
        options = {k: v for k, v in options.items() if k not in ("model", "backend")}
    return cls(camera=camera, **options)
