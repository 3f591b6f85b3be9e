"""GraphConfig: every setting of the sliding-window back end, loaded from ``configs/graph/*.yaml``.

Units: metres, radians, seconds. Sigmas are standard deviations; the tangent order of
every (x, y, theta) triple is GTSAM's Pose2 order (docs/conventions.md).

Example::

    cfg = load_graph_config("wheel", ["window=30", "visual.kernel=cauchy"])
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from bevfg.config import load_config
from bevfg.errors import ConfigError

__all__ = [
    "CONFIG_DIR",
    "BiasModel",
    "GraphConfig",
    "GyroNoiseConfig",
    "OutputModel",
    "RobustKernel",
    "ScaleModel",
    "SensorsConfig",
    "SmootherKind",
    "VisualNoiseConfig",
    "WheelNoiseConfig",
    "load_graph_config",
]

#: Where bare config names ("default", "wheel", ...) are looked up.
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "graph"

Sigmas3 = tuple[float, float, float]


class SmootherKind(str, enum.Enum):
    """Which GTSAM fixed-lag smoother runs the window."""

    INCREMENTAL = "incremental"  # gtsam.IncrementalFixedLagSmoother (iSAM2)
    BATCH = "batch"  # gtsam.BatchFixedLagSmoother (Levenberg-Marquardt over the window)


class RobustKernel(str, enum.Enum):
    """M-estimator on the whitened residual norm of each visual edge."""

    NONE = "none"
    HUBER = "huber"
    CAUCHY = "cauchy"


class ScaleModel(str, enum.Enum):
    """How a systematic wheel-odometry scale error is handled."""

    ALLOWANCE = "allowance"  # covariance += (scale_error * |t|)^2 along the translation of each increment
    STATE = "state"  # one scale state S (wheel distance = (1 + s) x true distance) estimated with the poses


class BiasModel(str, enum.Enum):
    """How the gyro yaw-rate bias is handled."""

    NONE = "none"  # no bias: dtheta variance from the noise density only
    ALLOWANCE = "allowance"  # bounded bias: variance += (bias_sigma * dt)^2 per interval
    STATE = "state"  # a bias state B(k) (random walk) estimated in the window


class OutputModel(str, enum.Enum):
    """How the online and fixed-lag outputs are built from the fixed-lag smoother's solves."""

    # Each pose = the previous output pose moved by the step into it of the solve that
    # outputs it (online: and by that solve's reshaping of the window), with that solve's
    # heading (docs/graph.md, "The online output").
    CHAINED = "chained"
    # Each pose = its own estimate in that solve: moves with every revision of the past.
    ESTIMATE = "estimate"


def _check_sigmas(name: str, sig: Iterable[float], allow_zero: bool = False) -> None:
    for s in sig:
        if not (s >= 0.0 if allow_zero else s > 0.0):
            raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {tuple(sig)}")


@dataclass(frozen=True)
class VisualNoiseConfig:
    """Noise model of the front end's relative poses T_ij."""

    kernel: RobustKernel = RobustKernel.HUBER  # robust kernel on visual edges
    kernel_param: float = 3.0  # kernel threshold on the whitened residual norm (in sigmas)
    inflation: float = 1.0  # the front end's covariance is multiplied by this ...
    sigma_floor: Sigmas3 = (0.005, 0.005, 0.0005)  # ... and these sigmas (m, m, rad) added in quadrature
    # Covariance for front ends that give none (RelativePose.cov is None): these sigmas
    # (m, m, rad) for a one-frame edge, scaled by sqrt(j - i) for skip edges.
    default_sigma: Sigmas3 = (0.10, 0.05, 0.01)

    def __post_init__(self):
        if self.kernel_param <= 0:
            raise ValueError(f"kernel_param must be > 0, got {self.kernel_param}")
        if self.inflation <= 0:
            raise ValueError(f"inflation must be > 0, got {self.inflation}")
        _check_sigmas("sigma_floor", self.sigma_floor, allow_zero=True)
        _check_sigmas("default_sigma", self.default_sigma)


@dataclass(frozen=True)
class WheelNoiseConfig:
    """Wheel odometry: random-walk noise growing with distance and turn, plus a scale error."""

    sigma_along: float = 0.02  # forward noise, m/sqrt(m): variance grows by sigma^2 per metre driven
    sigma_lateral: float = 0.05  # lateral noise (slip, lever arm to the axle), m/sqrt(m)
    # Yaw noise from driving, rad/sqrt(m): covers a left/right wheel-scale asymmetry of a few
    # 1e-3 over a 1.6 m track (a systematic 2 mrad per metre; docs/graph.md).
    sigma_yaw_per_m: float = 0.01
    sigma_yaw_per_rad: float = 0.05  # yaw noise from turning, rad/sqrt(rad)
    scale_model: ScaleModel = ScaleModel.STATE
    scale_error: float = 0.02  # 1-sigma systematic scale error: the allowance, or the prior sigma of the state
    sigma_floor: Sigmas3 = (0.002, 0.002, 0.0002)  # m, m, rad added in quadrature to every increment
    max_gap: float = 0.5  # s; a longer gap between wheel samples inside an interval is an error

    def __post_init__(self):
        _check_sigmas(
            "wheel sigmas",
            (self.sigma_along, self.sigma_lateral, self.sigma_yaw_per_m, self.sigma_yaw_per_rad, self.scale_error),
            allow_zero=True,
        )
        _check_sigmas("wheel sigma_floor", self.sigma_floor, allow_zero=True)
        if self.scale_model is ScaleModel.STATE and self.scale_error <= 0:
            raise ValueError("scale_model 'state' needs scale_error > 0 (the prior sigma of the scale state)")
        if self.max_gap <= 0:
            raise ValueError(f"wheel max_gap must be > 0, got {self.max_gap}")


@dataclass(frozen=True)
class GyroNoiseConfig:
    """Gyro yaw increments: white rate noise plus a bias (see BiasModel)."""

    noise_density: float = 0.0005  # rad/s/sqrt(Hz): angle random walk, var = density^2 * dt
    bias_model: BiasModel = BiasModel.STATE
    bias_sigma: float = 0.005  # rad/s: bias bound (allowance) or prior sigma of the first bias state
    bias_random_walk: float = 0.0002  # rad/s/sqrt(s): drift of the bias state between frames
    sigma_floor: float = 0.0001  # rad, added in quadrature to every increment
    max_gap: float = 0.5  # s; a longer gap between gyro samples inside an interval is an error

    def __post_init__(self):
        _check_sigmas(
            "gyro sigmas", (self.noise_density, self.bias_sigma, self.bias_random_walk, self.sigma_floor), True
        )
        if self.bias_model is BiasModel.STATE and (self.bias_sigma <= 0 or self.bias_random_walk <= 0):
            raise ValueError("bias_model 'state' needs bias_sigma > 0 and bias_random_walk > 0")
        if self.max_gap <= 0:
            raise ValueError(f"gyro max_gap must be > 0, got {self.max_gap}")


@dataclass(frozen=True)
class SensorsConfig:
    """Which measurements enter the graph."""

    visual: bool = True
    wheel: bool = False
    gyro: bool = False
    # A frame without any usable visual edge is tied to the previous frame by the wheel
    # increment when one is given, even if ``wheel`` is false (a warning says so).
    wheel_bridges_gaps: bool = True


@dataclass(frozen=True)
class GraphConfig:
    """The sliding-window Pose2 graph. See docs/graph.md.

    The defaults are those of the shipped configs: ``GraphConfig()`` is
    ``configs/graph/default.yaml`` (visual edges only); ``wheel.yaml`` differs from it only
    in the sensors it switches on, ``wheel_gyro.yaml`` also in ``wheel.sigma_yaw_per_m``
    (0.1: with a gyro the yaw is the gyro's) and ``outputs`` (chained: its bias state bends
    the past at every solve), ``no_kernel.yaml`` in ``visual.kernel``
    (``tests/graph/test_config.py`` holds them to that).
    """

    window: int = 20  # frames kept in the fixed-lag window (older frames are marginalised)
    max_visual_edges: int = 3  # K: visual edges per new frame, to the K most recent frames offered
    smoother: SmootherKind = SmootherKind.INCREMENTAL
    relinearize_threshold: float = 0.01  # iSAM2 relinearisation threshold (tangent units)
    batch_max_iterations: int = 100  # Levenberg-Marquardt iterations of the full-batch solve
    prior_sigma: Sigmas3 = (1e-3, 1e-3, 1e-4)  # m, m, rad on the first pose
    # A frame with no visual edge and no wheel increment is bridged from the previous frame
    # with a constant-velocity guess and these sigmas (m, m, rad) per frame bridged.
    bridge_sigma: Sigmas3 = (2.0, 1.0, 0.2)
    record_covariance: bool = False  # store marginal covariances (online and leaving the window)
    outputs: OutputModel = OutputModel.ESTIMATE  # how the online and fixed-lag outputs are built
    visual: VisualNoiseConfig = field(default_factory=VisualNoiseConfig)
    wheel: WheelNoiseConfig = field(default_factory=WheelNoiseConfig)
    gyro: GyroNoiseConfig = field(default_factory=GyroNoiseConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)

    def __post_init__(self):
        if self.window < 2:
            raise ValueError(f"window must be >= 2 frames, got {self.window}")
        if self.max_visual_edges < 1:
            raise ValueError(f"max_visual_edges must be >= 1, got {self.max_visual_edges}")
        if self.relinearize_threshold <= 0:
            raise ValueError(f"relinearize_threshold must be > 0, got {self.relinearize_threshold}")
        if self.batch_max_iterations < 1:
            raise ValueError(f"batch_max_iterations must be >= 1, got {self.batch_max_iterations}")
        _check_sigmas("prior_sigma", self.prior_sigma)
        _check_sigmas("bridge_sigma", self.bridge_sigma)


def load_graph_config(path_or_name: str | Path = "default", overrides: Iterable[str] = ()) -> GraphConfig:
    """Load a GraphConfig from a YAML file or a bare name in ``configs/graph/``.

    Args:
        path_or_name: a path to a YAML file, or a name like ``"default"`` meaning
            ``configs/graph/default.yaml``.
        overrides: ``key=value`` strings, dotted for sections (``visual.kernel=cauchy``).
    Raises:
        ConfigError: unknown name or key, wrong type or value.
    """
    p = Path(path_or_name)
    if p.suffix not in (".yaml", ".yml") and p.parent == Path(".") and not p.exists():
        p = CONFIG_DIR / f"{path_or_name}.yaml"
        if not p.is_file():
            names = sorted(q.stem for q in CONFIG_DIR.glob("*.yaml"))
            raise ConfigError(f"no graph config named {str(path_or_name)!r} in {CONFIG_DIR} (have: {', '.join(names)})")
    return load_config(GraphConfig, p, overrides)
