"""Settings of a training run (``TrainConfig``, sections ``data`` and ``optim``) and their checks.

One YAML file per named run lives in ``configs/train/``; loading is strict (unknown keys fail)
and accepts ``key=value`` overrides (dotted keys for the sections), through
:func:`bevfg.config.load_config`. :func:`network.train.train` runs one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bevfg.config import load_config
from bevfg.errors import ConfigError
from network.config import NetworkConfig
from network.pairs import PairConfig

__all__ = ["DataConfig", "OptimConfig", "TrainConfig", "check_network_fits", "check_train_config", "load_train_config"]


@dataclass(frozen=True)
class DataConfig:
    """Where the training and validation pairs come from, and how many per epoch."""

    train: tuple[str, ...] = ("data/sim/train",)  # dataset roots or sequence directories
    val: tuple[str, ...] = ("data/sim/val",)
    pairs: PairConfig = field(default_factory=PairConfig)
    pairs_per_epoch: int = 2000  # pairs drawn per epoch (the lr decays once per epoch)
    val_pairs: int = 128  # held-out pairs scored at each validation
    val_stride: int = 3  # frames between the frames of the chained validation trajectory
    augment: bool = True  # photometric jitter (brightness, contrast, gamma, noise)
    # Share of training pairs shown mirrored left-right (network.mirror: both images flipped,
    # the motion (x, -y, -θ), the roll negated); needs a camera that is its own mirror image.
    mirror_prob: float = 0.0
    # The camera the model is built for: a sequence directory ("": the first training sequence's).
    # Sequences of another camera at the same centre are warped into it (network.warp).
    camera: str = ""
    # Share of the training pairs drawn from each data.train entry (one weight per entry,
    # normalised; within an entry in proportion to its sequences' candidate pairs). Empty: every
    # sequence in proportion to its candidate pairs.
    weights: tuple[float, ...] = ()
    # Labelled clips of any camera scored at every validation (network.realval): per clip and
    # gap the forward-scale ratio, step translation error and yaw error -> real_val.csv.
    real_val: tuple[str, ...] = ()
    real_val_gaps: tuple[int, ...] = (3, 6, 9)  # frame gaps of the scored pairs
    real_val_frames: int = 24  # frames encoded per clip at each validation (0: every frame of the gaps' grid)


@dataclass(frozen=True)
class OptimConfig:
    """Optimiser, schedule, stopping rule and the weights of the losses."""

    batch_size: int = 8  # pairs per optimiser step (over all ranks)
    lr: float = 1e-4  # Adam learning rate (paper)
    weight_decay: float = 1e-4  # paper
    lr_decay: float = 0.95  # exponential decay per epoch (paper)
    grad_clip: float = 5.0  # max gradient norm
    epochs: int = 50  # paper
    max_steps: int | None = None  # stop after this many optimiser steps
    time_budget_min: float | None = None  # stop after this much wall-clock training time
    alpha: float = 10.0  # rotation weight of the loss (paper)
    gkp_steps: int = 0  # GKP: W_valid = 1 for the first N steps
    gct_steps: int = 0  # GCT: translation from the GT rotation for the first N steps
    # Match supervision (a lever beyond the paper's pose-only loss, 0 = off): Huber distance,
    # in metres, between each keypoint's soft match and where the true motion puts it.
    match_weight: float = 0.0
    # Match cross-entropy (0 = off): -log of each keypoint's match probability at its true
    # position; unlike the distance it keeps a strong gradient when the softmax is saturated.
    match_ce_weight: float = 0.0
    # Depth supervision (BEVDepth-style, 0 = off): cross-entropy of each frustum cell's depth
    # distribution against the depth bin of the sequence's depth_2/ maps (the simulator's rendered
    # depth; no reader projects LiDAR into such maps yet).
    depth_weight: float = 0.0
    # Attitude head (network attitude: learned; 0 = off): smooth-L1 of the head's pitch and roll,
    # in degrees, against the ground truth. The lift uses the true attitude while training.
    attitude_weight: float = 0.0


@dataclass(frozen=True)
class TrainConfig:
    """A training run: the network, its data and optimiser, and the run directory's bookkeeping."""

    network: str = "cpu"  # network config name (configs/network/NAME.yaml) or path
    network_overrides: tuple[str, ...] = ()  # key=value overrides of the network config
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    use_valid: bool = True  # False: validity weights off throughout (the paper's UKVW ablation)
    init_from: str = ""  # fine-tune: start from this checkpoint's / model.pt's weights (same network); not on resume
    seed: int = 0
    out: str = "runs/cpu"  # run directory (checkpoints, logs, config)
    checkpoint_every: int = 200  # optimiser steps between checkpoints
    val_every: int = 500  # optimiser steps between validations (0: only at the end)
    log_every: int = 10  # optimiser steps between CSV log rows
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    amp: bool = True  # bf16 autocast on CUDA (ignored on CPU)
    threads: int = 0  # torch CPU threads (0: torch's default)


def load_train_config(path: str | Path | None, overrides=()) -> TrainConfig:
    """Load a TrainConfig from YAML (None: the defaults) with ``key=value`` overrides; strict keys."""
    return load_config(TrainConfig, path, overrides)


def check_train_config(cfg: TrainConfig) -> None:
    """Raise ConfigError for settings no run can use (checked before anything is opened)."""
    if cfg.optim.batch_size < 1:
        raise ConfigError("optim.batch_size must be >= 1")
    if cfg.optim.depth_weight < 0:
        raise ConfigError(f"optim.depth_weight must be >= 0, got {cfg.optim.depth_weight}")
    if cfg.optim.attitude_weight < 0:
        raise ConfigError(f"optim.attitude_weight must be >= 0, got {cfg.optim.attitude_weight}")
    d = cfg.data
    if d.weights and (len(d.weights) != len(d.train) or min(d.weights) < 0 or sum(d.weights) <= 0):
        raise ConfigError(
            f"data.weights {list(d.weights)} must give one weight >= 0 per data.train entry ({len(d.train)}), "
            "not all zero"
        )
    if d.real_val and (not d.real_val_gaps or min(d.real_val_gaps) < 1):
        raise ConfigError(f"data.real_val_gaps must be frame gaps >= 1, got {list(d.real_val_gaps)}")


def check_network_fits(cfg: TrainConfig, net_cfg: NetworkConfig) -> None:
    """Raise ConfigError when the losses ``cfg.optim`` asks for do not fit the network ``net_cfg``."""
    if net_cfg.pose_head == "regress" and (cfg.optim.match_weight > 0 or cfg.optim.match_ce_weight > 0):
        raise ConfigError(
            "optim.match_weight / match_ce_weight need keypoint matches: set them to 0 for pose_head=regress"
        )
    if (net_cfg.attitude == "learned") != (cfg.optim.attitude_weight > 0):
        raise ConfigError(
            f"optim.attitude_weight ({cfg.optim.attitude_weight}) trains the attitude head: set it > 0 exactly "
            f"when the network has attitude: learned (this one: {net_cfg.attitude})"
        )
