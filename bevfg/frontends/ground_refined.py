"""``bev-dwpvo-ground``, the default front end: a levelled BEV-DWPVO model, each step refined at ground resolution.

Every frame is also warped onto its levelled ground at the same attitude by an ``ipm-level``
tracker (:class:`bevfg.frontends.ipm.LevelledIpmFrontEnd`, 0.05 m per pixel, 3 to ``x_max_m``
metres ahead, ``y_half_m`` either side). :class:`GroundRefiner` owns that tracker and refines one
network step T_ij (3, 3):

1. the tracker's corners start where a guess of the step puts them (the network's step, or a
   prior: the pipeline's prediction for a skip edge), and it fits the matches within
   ``fit_x_max_m`` ahead in the later frame (all of them when those give no fit);
2. the forward (x) translation becomes the tracker's when its step is ok and its translation lies
   within ``gate_m`` metres of the guess's (:func:`refine_forward`): its forward errors are a third
   of the network's, its yaw errors twice, so the lateral translation and the yaw stay the network's;
3. the yaw moves ``yaw_weight`` of the way to that of the tracker's fit of its matches over the whole
   reach (which resolves the heading), within ``yaw_y_half_m`` either side — the road corridor: the
   raised pavements beyond the kerbs, warped as if they were road, turn that heading by +0.3–0.5°
   per step on the simulator's worlds — under the same gate (:func:`blend_yaw`);
4. with ``nonholonomic`` the lateral translation is the one the forward motion and the yaw imply for
   a vehicle rolling without side slip, its body origin ``rear_axle_m`` ahead of the rear axle
   (:func:`bevfg.geometry.nonholonomic_step`; the simulator's origin is the rear axle, so 0).

The covariance is the network's, recalibrated in shape for this front end where the model card has
one (``calibration.edge_shape["bev-dwpvo-ground"]``, applied in :meth:`NetworkFrontEnd.match`): the
refined steps err in another shape than the network's (a lateral tied to the yaw). The attitude is
what makes the ground warp usable: a levelled model is needed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode
from bevfg.frontends.ipm import LevelledIpmFrontEnd
from bevfg.frontends.network import NetworkFrontEnd
from bevfg.geometry import nonholonomic_step, se2, se2_xyt, wrap_angle
from bevfg.types import Camera, RelativePose

__all__ = ["GroundRefineConfig", "GroundRefinedFrontEnd", "GroundRefiner", "RefinedStep", "blend_yaw", "refine_forward"]

_NEAR_EDGE_M = 3.0  # the tracker BEV's near edge, metres ahead


@dataclass(frozen=True)
class GroundRefineConfig:
    """How :class:`GroundRefiner` refines a step (defaults: the ``bev-dwpvo-ground`` front end's)."""

    gate_m: float = 0.8  # a tracker fit counts within this many metres of the guess's translation
    fit_x_max_m: float | None = 10.0  # forward fit: matches nearer than this in the later frame, m (None: all)
    yaw_y_half_m: float | None = 1.5  # heading fit: matches within this many m either side (None: the whole reach)
    yaw_weight: float = 0.5  # share of the way the yaw moves to the tracker's heading fit (0: no blend)
    nonholonomic: bool = True  # lateral translation from the forward motion and yaw (no side slip)
    rear_axle_m: float = 0.0  # body origin ahead of the rear-axle centre, m
    x_max_m: float = 25.0  # the tracker BEV's forward reach (from 3 m), m
    y_half_m: float = 6.0  # the tracker BEV's lateral reach either side, m

    def __post_init__(self):
        if not self.gate_m > 0:
            raise BevfgError(f"ground refine: gate_m must be > 0, got {self.gate_m}")
        if self.fit_x_max_m is not None and not self.fit_x_max_m > _NEAR_EDGE_M:
            raise BevfgError(
                f"ground refine: fit_x_max_m must lie beyond the ground BEV's near edge ({_NEAR_EDGE_M:g} m), "
                f"got {self.fit_x_max_m}"
            )
        if self.yaw_y_half_m is not None and not self.yaw_y_half_m > 0:
            raise BevfgError(f"ground refine: yaw_y_half_m must be > 0, got {self.yaw_y_half_m}")
        if not 0.0 <= self.yaw_weight <= 1.0:
            raise BevfgError(f"ground refine: yaw_weight must be in [0, 1], got {self.yaw_weight}")
        if not (self.x_max_m > _NEAR_EDGE_M and self.y_half_m > 0):
            raise BevfgError(f"ground refine: empty tracker BEV (x_max_m {self.x_max_m}, y_half_m {self.y_half_m})")


class RefinedStep(NamedTuple):
    """A network step after :meth:`GroundRefiner.refine`.

    Attributes:
        T_ij: (3, 3) the refined step. refined: its x is the tracker's. yaw_blended: its yaw moved.
        ground_ok: the tracker's forward fit is ok. ground_dx: that fit's x minus the network's, metres.
    """

    T_ij: np.ndarray
    refined: bool
    yaw_blended: bool
    ground_ok: bool
    ground_dx: float

    @property
    def diagnostics(self) -> dict[str, float]:
        """The ``edges.csv`` columns: ground_refined, ground_yaw (1/0), ground_ok, ground_dx."""
        return {"ground_refined": float(self.refined), "ground_yaw": float(self.yaw_blended),
                "ground_ok": float(self.ground_ok), "ground_dx": self.ground_dx}  # fmt: skip


class GroundRefiner:
    """The ground tracker of one camera and the refinement of network steps with it (module docstring)."""

    def __init__(self, camera: Camera, cfg: GroundRefineConfig = GroundRefineConfig()):
        self.cfg = cfg
        self.tracker = LevelledIpmFrontEnd(
            camera, x_range=(_NEAR_EDGE_M, float(cfg.x_max_m)), y_range=(-float(cfg.y_half_m), float(cfg.y_half_m)),
            fit_x_max=cfg.fit_x_max_m,
        )  # fmt: skip

    def encode(self, image: np.ndarray, k: int, t: float, attitude) -> FrameCode:
        """The tracker's code of one (H, W, 3) RGB image warped at the body's (pitch, roll), radians."""
        return self.tracker.encode(image, k, t, attitude=attitude)

    def refine(
        self, T_net: np.ndarray, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None, net_ok=True
    ) -> RefinedStep:
        """Refine the network's step ``T_net`` (3, 3) between two tracker codes.

        ``prior`` (3, 3), a guess of T_ij (the pipeline's prediction for a skip edge), seeds and gates
        the tracker instead of ``T_net``. With ``net_ok`` False the step is kept as it is (the tracker
        still runs, for the diagnostics).
        """
        cfg, tracker = self.cfg, self.tracker
        T_net = np.asarray(T_net, dtype=np.float64)
        seed = T_net if prior is None else np.asarray(prior, dtype=np.float64)
        corr = tracker.correspondences(code_i, code_j, prior=seed)
        near = tracker.fit(code_i, code_j, corr)
        T, refined, turned = T_net, False, False
        if net_ok:
            T, refined = refine_forward(T, near, cfg.gate_m, reference=seed)
            if cfg.yaw_weight > 0:
                same = cfg.yaw_y_half_m is None and tracker.fit_x_max is None  # the heading fit is the forward one
                whole = near if same else tracker.fit_corridor(code_i, code_j, corr, cfg.yaw_y_half_m)
                T, turned = blend_yaw(T, whole, cfg.yaw_weight, cfg.gate_m, reference=seed)
            if cfg.nonholonomic:
                T = nonholonomic_step(T, cfg.rear_axle_m)
        return RefinedStep(T, refined, turned, near.ok, float(near.T_ij[0, 2] - T_net[0, 2]))


def refine_forward(
    T_net: np.ndarray, ground: RelativePose, gate_m: float, reference: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """A step T_ij (3, 3) with its forward translation taken from a ground-resolution match.

    ``ground`` (an ``ipm-level`` match seeded with ``T_net``, or with ``reference``) replaces
    the forward (x) translation of ``T_net`` when it is ok and its translation lies within
    ``gate_m`` metres of ``reference``'s (default ``T_net``'s); the lateral translation and the
    yaw stay ``T_net``'s. Returns the step and whether it was refined.
    """
    T_net = np.asarray(T_net, dtype=np.float64)
    if not _within_gate(ground, T_net if reference is None else reference, gate_m):
        return T_net.copy(), False
    T = T_net.copy()
    T[0, 2] = ground.T_ij[0, 2]
    return T, True


def blend_yaw(
    T: np.ndarray, ground: RelativePose, weight: float, gate_m: float, reference: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """A step T_ij (3, 3) with its yaw moved ``weight`` of the way to a ground match's.

    ``ground`` (an ``ipm-level`` match of the whole reach, seeded with ``reference``, default
    ``T``) counts when it is ok and its translation lies within ``gate_m`` metres of
    ``reference``'s; the translation stays ``T``'s. ``weight`` 0 keeps ``T``'s yaw, 1 takes the
    tracker's. Returns the step and whether the yaw was blended.
    """
    T = np.asarray(T, dtype=np.float64)
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"yaw weight must be in [0, 1], got {weight}")
    if weight == 0.0 or not _within_gate(ground, T if reference is None else reference, gate_m):
        return T.copy(), False
    x, y, th = se2_xyt(T)
    d = se2_xyt(ground.T_ij)[2] - th
    return se2(x, y, th + weight * float(wrap_angle(d))), True  # along the shorter arc


def _within_gate(ground: RelativePose, reference: np.ndarray, gate_m: float) -> bool:
    """Whether a ground match counts: ok, its translation within ``gate_m`` metres of ``reference`` (3, 3)'s."""
    ref = np.asarray(reference, dtype=np.float64)
    return bool(ground.ok and np.linalg.norm(ground.T_ij[:2, 2] - ref[:2, 2]) < gate_m)


_D = GroundRefineConfig()


class GroundRefinedFrontEnd(NetworkFrontEnd):
    """``bev-dwpvo-ground``: :class:`NetworkFrontEnd` (a levelled model) + :class:`GroundRefiner`.

    Options (``make_frontend`` / ``bevfg run`` names) map onto :class:`GroundRefineConfig`:
    ``gate_m``, ``ground_fit_x_max_m`` (fit_x_max_m), ``ground_yaw_y_half_m`` (yaw_y_half_m),
    ``ground_yaw_weight`` (yaw_weight), ``nonholonomic``, ``rear_axle_m``; the tracker's BEV keeps
    its default reach. ``diagnostics``: the network's, plus :attr:`RefinedStep.diagnostics`.
    """

    name = "bev-dwpvo-ground"
    description = "levelled BEV-DWPVO, each step's forward motion and heading refined by a ground tracker"
    takes_prior = True

    def __init__(
        self,
        camera: Camera,
        model: str | Path,
        backend: str = "onnx",
        device: str = "cpu",
        gate_m: float = _D.gate_m,
        ground_fit_x_max_m: float | None = _D.fit_x_max_m,
        ground_yaw_y_half_m: float | None = _D.yaw_y_half_m,
        ground_yaw_weight: float = _D.yaw_weight,
        nonholonomic: bool = _D.nonholonomic,
        rear_axle_m: float = _D.rear_axle_m,
    ):
        super().__init__(camera, model, backend, device)
        if not self.needs_attitude:
            raise BevfgError(
                f"{self.model_path}: bev-dwpvo-ground refines a levelled model's steps (network attitude: given, "
                f"e.g. models/bevdwpvo-cpu-level); this model takes images only (attitude {self.cfg.attitude!r})"
            )
        refine = GroundRefineConfig(
            gate_m=float(gate_m),
            fit_x_max_m=None if ground_fit_x_max_m is None else float(ground_fit_x_max_m),
            yaw_y_half_m=None if ground_yaw_y_half_m is None else float(ground_yaw_y_half_m),
            yaw_weight=float(ground_yaw_weight),
            nonholonomic=bool(nonholonomic),
            rear_axle_m=float(rear_axle_m),
        )
        self.refiner = GroundRefiner(camera, refine)

    def describe(self) -> dict:
        c = self.refiner.cfg
        return {**super().describe(), "name": self.name, "ground_refine_gate_m": c.gate_m,
                "ground_fit_x_max_m": c.fit_x_max_m, "ground_yaw_y_half_m": c.yaw_y_half_m,
                "ground_yaw_weight": c.yaw_weight, "nonholonomic": c.nonholonomic,
                "rear_axle_m": c.rear_axle_m}  # fmt: skip

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        net = super().encode(image, k, t, attitude)
        return FrameCode(k, t, (net.data, self.refiner.encode(image, k, t, attitude).data))

    @staticmethod
    def _part(code: FrameCode, n: int) -> FrameCode:
        return FrameCode(code.k, code.t, code.data[n])

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """The network's step refined by :meth:`GroundRefiner.refine`. ``prior`` (3, 3), a guess of T_ij
        (the pipeline's prediction for a skip edge), seeds and gates the tracker instead of the network's step."""
        rel = super().match(self._part(code_i, 0), self._part(code_j, 0))
        step = self.refiner.refine(rel.T_ij, self._part(code_i, 1), self._part(code_j, 1), prior, net_ok=rel.ok)
        return replace(rel, T_ij=step.T_ij, diagnostics={**rel.diagnostics, **step.diagnostics})

    def figure_codes(self, code_i: FrameCode, code_j: FrameCode) -> tuple[FrameCode, FrameCode]:
        """The network's figure of the pair (:meth:`NetworkFrontEnd.figure_codes`), in codes of this front end."""
        fig_i, fig_j = super().figure_codes(self._part(code_i, 0), self._part(code_j, 0))
        return FrameCode(fig_i.k, fig_i.t, (fig_i.data, None)), FrameCode(fig_j.k, fig_j.t, (fig_j.data, None))

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: Path) -> Path | None:
        return super().plot_matches(self._part(code_i, 0), self._part(code_j, 0), path)
