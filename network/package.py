"""A shippable model directory from a training checkpoint (``bevfg export``).

``OUT/model.pt`` (weights, network config, camera, training state and metrics; no
optimiser), ``OUT/encoder.onnx`` + ``OUT/matcher.onnx`` (separate graphs so each frame
is encoded once), and ``OUT/model_card.json`` (config, data, steps, metrics, sizes).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from bevfg.config import to_dict
from bevfg.io import atomic_write_text
from network.checkpoint import camera_to_dict, load_checkpoint, model_from_checkpoint
from network.dataset import input_camera
from network.inference import file_sha256

#: Model-card fields package_model writes itself (everything else is an extra field).
_GENERATED = ("name", "created", "network", "network_config", "camera", "training", "validation", "parameters", "files")


def _sha256(path: Path) -> str:
    return file_sha256(path)[:16]


def inherited_stride(ckpt: dict) -> int:
    """The frame stride for a model card: that of the model a fine-tuning run started from
    (``init_from``: a model directory or its model.pt, whose card gives one), else 1."""
    src = (ckpt.get("train_config") or {}).get("init_from") or ""
    if not src:
        return 1
    path = Path(src)
    card = (path if path.is_dir() else path.parent) / "model_card.json"
    try:
        return int(json.loads(card.read_text()).get("recommended_stride", 1))
    except (OSError, ValueError, TypeError):
        return 1


def package_model(
    checkpoint: str | Path, out_dir: str | Path, camera=None, extra_card: dict | None = None, onnx: bool = True
) -> Path:
    """Write model.pt, the ONNX pair and model_card.json into ``out_dir``.

    Args:
        checkpoint: a training checkpoint (``last.ckpt`` / ``final.ckpt``) or a model.pt.
        camera: export for this camera (bevfg.types.Camera at any size; it is resized to the
            network input). Default: the camera the model was trained with.
        extra_card: more fields for the model card (e.g. held-out metrics).
        onnx: False writes no ONNX pair (a smaller directory for the torch backend only).
    """
    from network.export import export_onnx

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    card_path = out / "model_card.json"
    if card_path.is_file() and Path(checkpoint).resolve() == (out / "model.pt").resolve():
        # Re-exporting a model directory in place (e.g. adding the ONNX pair): keep its card's extra
        # fields (calibration, recommended stride, held-out metrics).
        old = json.loads(card_path.read_text())
        extra_card = {**{k: v for k, v in old.items() if k not in _GENERATED}, **(extra_card or {})}
    ckpt = load_checkpoint(checkpoint)
    model, _ = model_from_checkpoint(checkpoint)
    if camera is not None:
        model.set_camera(input_camera(camera, model.cfg))
    slim = {k: ckpt[k] for k in ("format", "network_config", "train_config", "state", "metrics", "data") if k in ckpt}
    slim["camera"] = camera_to_dict(model.camera)
    slim["model"] = model.state_dict()
    tmp = out / ".model.pt.tmp"
    torch.save(slim, tmp)
    os.replace(tmp, out / "model.pt")
    if onnx:
        onnx_files = list(export_onnx(model, out))
    else:  # no stale graphs of an earlier export beside a new model.pt
        onnx_files = []
        for name in ("encoder.onnx", "matcher.onnx", "network.json"):
            (out / name).unlink(missing_ok=True)
    n_params = sum(p.numel() for p in model.parameters())
    card = {
        "name": out.name,
        "created": time.strftime("%Y-%m-%d %H:%M:%S"),
        "network": ckpt["network_config"].get("name"),
        "network_config": ckpt["network_config"],
        "camera": slim["camera"],
        "training": {
            "config": ckpt.get("train_config"),
            "data": ckpt.get("data"),
            "steps": ckpt.get("state", {}).get("step"),
            "pairs_seen": ckpt.get("state", {}).get("pairs_seen"),
            "train_seconds": ckpt.get("state", {}).get("train_seconds"),
        },
        "validation": ckpt.get("metrics"),
        "parameters": n_params,
        "files": {p.name: {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in (out / "model.pt", *onnx_files)},
    }
    card.update(extra_card or {})
    if "recommended_stride" not in card:
        card["recommended_stride"] = inherited_stride(ckpt)
    atomic_write_text(card_path, json.dumps(to_dict(card), indent=2, default=str) + "\n")
    return out
