"""Training checkpoints: what a run saves, how it resumes or fine-tunes, and a network rebuilt from one.

A checkpoint (``CHECKPOINT_FORMAT``) is one ``torch.save``d dict: the network and training
configs (plain dicts), the camera, the model, optimiser and scheduler states, the loop's
:class:`TrainState`, the CPU RNG state, the last validation metrics and the data roots.
Files are written atomically (a temporary file renamed over the old one), so an interrupted
run always leaves a readable ``last.ckpt``.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from bevfg.config import apply_overrides, from_dict, to_dict
from bevfg.errors import BevfgError, ConfigError, MissingFileError
from bevfg.types import Camera
from network.config import NetworkConfig
from network.model import BEVOdometryNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "INIT_MAY_DIFFER",
    "TrainState",
    "atomic_torch_save",
    "build_model",
    "camera_from_dict",
    "camera_to_dict",
    "init_from_checkpoint",
    "load_checkpoint",
    "load_grown",
    "model_from_checkpoint",
    "resume_from_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "bevfg-checkpoint-1"

#: Network settings a fine-tuning run (``init_from``) may change: the calibration factor, the
#: lift stride (a finer stride adds FPN lateral layers, which start at zero: see :func:`load_grown`),
#: the attitude source (a learned head starts at its init) and the input size (every weight is
#: convolutional; the lift's tables are rebuilt for the new camera).
INIT_MAY_DIFFER = ("cov_scale", "lift_stride", "attitude", "image_width", "image_height", "crop_top", "pitch_ridge")


@dataclass
class TrainState:
    """Where the training loop stands; saved with every checkpoint so a resume continues exactly."""

    step: int = 0  # optimiser steps taken
    epoch: int = 0  # epochs completed (the lr has decayed this many times)
    pos: int = 0  # index in the epoch's pair list of the next batch's first pair
    train_seconds: float = 0.0  # wall-clock seconds spent in optimiser steps
    pairs_seen: int = 0  # training pairs consumed (over all ranks)


def atomic_torch_save(obj, path: Path) -> None:
    """``torch.save(obj, path)`` through a temporary file renamed over ``path``."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def build_model(net_cfg: NetworkConfig, camera: Camera) -> BEVOdometryNet:
    """The network of a config for images of ``camera`` (the network's input camera)."""
    return BEVOdometryNet(net_cfg, camera)


def camera_to_dict(camera: Camera) -> dict:
    """A camera as plain lists and ints (what a checkpoint stores)."""
    return {
        "K": np.asarray(camera.K).tolist(),
        "T_body_cam": np.asarray(camera.T_body_cam).tolist(),
        "width": int(camera.width),
        "height": int(camera.height),
    }


def camera_from_dict(d: dict) -> Camera:
    """Inverse of :func:`camera_to_dict`."""
    return Camera(np.array(d["K"]), np.array(d["T_body_cam"]), int(d["width"]), int(d["height"]))


def save_checkpoint(path: Path, *, cfg, net_cfg: NetworkConfig, camera: Camera, model, opt, sched,
                    state: TrainState, metrics: dict | None, data: dict) -> None:  # fmt: skip
    """Write a checkpoint of a run atomically (``cfg``: its TrainConfig; ``data``: its sequence roots)."""
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "network_config": to_dict(net_cfg),
        "train_config": to_dict(cfg),
        "camera": camera_to_dict(camera),
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict(),
        "state": asdict(state),
        "rng_cpu": torch.get_rng_state(),
        "metrics": metrics or {},
        "data": data,
    }
    atomic_torch_save(ckpt, path)


def load_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """Read a training checkpoint, checking its format.

    The file is unpickled with ``weights_only=True``: a checkpoint holds only tensors and plain
    data, so one that carries anything else (a pickled function or object, which could run code
    as it loads) is refused before any of it runs.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "checkpoint")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise BevfgError(
            f"{path}: refused to load: besides tensors and plain data it holds {_unsafe_globals(path)}, "
            "which could run code as it loads (a bevfg checkpoint never does; open only files you trust)"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise BevfgError(f"{path}: not a bevfg checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
    return ckpt


def _unsafe_globals(path: Path) -> str:
    """The pickled callables and classes of ``path`` that the safe unpickler refuses, for a message."""
    try:
        names = torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception:  # a damaged file: the refusal itself is what matters
        names = []
    return ", ".join(names[:5]) if names else "objects of other types"


def resume_from_checkpoint(path: Path, model, opt, sched, device) -> TrainState:
    """Restore a run from its checkpoint: weights, optimiser, schedule, CPU RNG; returns the loop state."""
    ckpt = load_checkpoint(path, map_location=device)
    model.load_state_dict(ckpt["model"])
    opt.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict(ckpt["scheduler"])
    torch.set_rng_state(ckpt["rng_cpu"])
    return TrainState(**ckpt["state"])


def load_grown(model: BEVOdometryNet, state: dict) -> list[str]:
    """Load ``state`` into ``model``, which may have layers the state lacks.

    FPN laterals of a finer ``lift_stride`` than the state's network are zero-initialised, so
    the grown network starts from the old one's features bilinearly upsampled to the finer
    stride; a new attitude head keeps its own initialisation (it starts at the nominal mount).
    Any other missing or unexpected key is an error. Returns the new layers' keys.
    """
    missing, unexpected = model.load_state_dict(state, strict=False)
    new_ok = ("image_encoder.fpn.lateral.", "attitude_head.")
    foreign = [k for k in missing if not k.startswith(new_ok)] + list(unexpected)
    if foreign:
        raise ConfigError(f"init_from: weights do not fit this network (e.g. {foreign[:3]})")
    params = dict(model.named_parameters())
    with torch.no_grad():
        for k in missing:
            if k.startswith("image_encoder.fpn.lateral.") and k in params:
                params[k].zero_()
    return sorted(missing)


def init_from_checkpoint(model: BEVOdometryNet, net_cfg: NetworkConfig, path: str, device, verbose: bool) -> None:
    """Fine-tuning: load the weights of checkpoint ``path`` (only weights; the caller's counters start fresh).

    Its network config must equal ``net_cfg`` but for :data:`INIT_MAY_DIFFER` (read through the
    dataclass, so fields added since it was saved take their defaults; the calibration factor may
    differ: recalibrate after fine-tuning).
    """
    init = load_checkpoint(path, map_location=device)
    theirs = to_dict(from_dict(NetworkConfig, init["network_config"], f"{path}:network_config"))
    diff = sorted(k for k, v in to_dict(net_cfg).items() if k not in INIT_MAY_DIFFER and theirs[k] != v)
    if diff:
        raise ConfigError(f"init_from {path}: its network config differs from this run's in {diff}")
    grown = load_grown(model, init["model"])
    if grown and verbose:
        print(f"init_from: new layers zero-initialised (finer lift_stride): {', '.join(grown)}")
    if verbose:
        print(f"fine-tuning from {path} (trained {init.get('state', {}).get('step')} steps)")


def model_from_checkpoint(
    path: str | Path, camera=None, map_location="cpu", net_overrides=()
) -> tuple[BEVOdometryNet, dict]:
    """Rebuild the network of a checkpoint in eval mode.

    ``camera``: the camera of the images the model will see (a source camera: cropped and resized
    to the network's input, :func:`network.dataset.input_camera`); default the checkpoint's own.
    ``net_overrides``: ``key=value`` changes to its network config that keep the weights' shapes
    (the input size or crop, the pitch-aware solve: a model evaluated at test time); a change of the input
    needs ``camera``.
    """
    from network.dataset import input_camera

    ckpt = load_checkpoint(path, map_location)
    where = f"{path}:network_config"
    net_cfg = from_dict(NetworkConfig, apply_overrides(ckpt["network_config"], net_overrides), where)
    stored = from_dict(NetworkConfig, ckpt["network_config"], where)
    same_input = all(getattr(net_cfg, k) == getattr(stored, k) for k in ("image_width", "image_height", "crop_top"))
    if camera is None and not same_input:
        raise ValueError("net_overrides change the network's input: give the camera of its images")
    cam = camera_from_dict(ckpt["camera"]) if camera is None else input_camera(camera, net_cfg)
    model = build_model(net_cfg, cam)
    model.load_state_dict(ckpt["model"])
    model.use_valid = bool((ckpt.get("train_config") or {}).get("use_valid", True))  # UKVW models match without
    model.eval()
    return model, ckpt
