"""Self-supervised fine-tuning of a learned front end on the user's own footage (``bevfg adapt``).

:func:`adapt` takes a model (a model directory or a checkpoint) and sequences without ground
truth, makes pseudo-labels for them (:mod:`bevfg.pipeline.pseudo_labels`: the vehicle's speed
and yaw-rate logs dead-reckoned, or the geometric front end's steps chained), and fine-tunes the
model with the training loop of :func:`network.train.train` (its checkpoints, resume and pair
sampler) on pairs whose targets and pose-loss weights come from those labels. The network is
rebuilt for the sequences' camera. OUT receives:

- ``model.pt``, ``model_card.json`` (+ ``encoder.onnx``, ``matcher.onnx``, ``network.json``
  unless ``onnx=false``): a model directory as ``bevfg export`` writes, for ``bevfg run --model OUT``;
  the card's ``adapted`` entry says what it was adapted from, on which sequences, with which
  labels, the steps, and the weighted error against the pseudo-labels before and after;
- ``train/``: the training run (config.yaml, network.yaml, log.csv, last.ckpt, final.ckpt);
- ``labels/``: each sequence's pseudo-labels (``NN_NAME.npz``: poses, step weights, source),
  reused when the command is run again;
- ``adapt.json``: the record of the run (what the card's ``adapted`` entry holds).

Running the same command again resumes from ``train/last.ckpt``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bevfg.config import from_dict, load_config, save_config, to_dict
from bevfg.errors import BevfgError, ConfigError, MissingFileError
from bevfg.io import atomic_write_text
from bevfg.pipeline.pseudo_labels import LabelConfig, LabelSource, check_labels_possible, resolve_source
from network.labels import PseudoTargets, TrajectoryLabels
from network.pairs import PairConfig

__all__ = ["AdaptConfig", "adapt", "load_adapt_config", "pseudo_errors", "source_checkpoint"]


@dataclass(frozen=True)
class AdaptConfig:
    """Settings of an adaptation run (defaults: ~150 steps, minutes on two CPU cores for a 100-frame clip)."""

    labels: LabelSource = LabelSource.AUTO  # speed | geometric | auto (the --labels flag)
    steps: int = 150  # optimiser steps
    batch_size: int = 4  # pairs per step
    lr: float = 1e-4  # Adam learning rate (half the shipped fine-tuning's: start from a trained model)
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    alpha: float = 10.0  # rotation weight of the pose loss, m/rad
    match_ce_weight: float | None = None  # None: the source model's training value
    augment: bool = True  # photometric jitter
    pairs: PairConfig | None = None  # None: the source model's training pairs (their max_m bounds its skip edges)
    eval_pairs: int = 32  # pairs scored against the pseudo-labels before and after
    onnx: bool = True  # export the ONNX pair for the adapted camera
    seed: int = 0
    threads: int = 0  # torch CPU threads (0: torch's default)
    device: str = "auto"
    checkpoint_every: int = 25
    time_budget_min: float | None = None  # stop training after this much time
    label: LabelConfig = field(default_factory=LabelConfig)

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 1 or self.eval_pairs < 1:
            raise ConfigError("steps, batch_size and eval_pairs must be >= 1")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")


def load_adapt_config(path: str | Path | None, overrides=()) -> AdaptConfig:
    """An AdaptConfig from YAML (None: the defaults) with ``key=value`` overrides; strict keys."""
    return load_config(AdaptConfig, path, overrides)


def source_checkpoint(model: str | Path) -> tuple[Path, dict]:
    """(checkpoint file, model card or {}) of a model directory (its model.pt) or a checkpoint file."""
    model = Path(model)
    if model.is_dir():
        ckpt = model / "model.pt"
        if not ckpt.is_file():
            raise MissingFileError(ckpt, "model checkpoint (model.pt) of the model directory")
        card = model / "model_card.json"
        return ckpt, json.loads(card.read_text()) if card.is_file() else {}
    if not model.is_file():
        raise MissingFileError(model, "model directory or checkpoint")
    return model, {}


# ----------------------------------------------------------------------------- labels


def _labels_path(out: Path, k: int, seq) -> Path:
    return out / "labels" / f"{k:02d}_{seq.name}.npz"


def _load_labels(path: Path, seq, source: LabelSource) -> TrajectoryLabels | None:
    """The cached labels of ``seq`` at ``path`` when they are of that sequence and source, else None."""
    if not path.is_file():
        return None
    with np.load(path) as z:
        if str(z["root"]) != str(seq.root) or str(z["source"]) != source.value or len(z["poses"]) != len(seq):
            return None
        return TrajectoryLabels(z["poses"], z["step_weight"], source.value)


def _labels(out: Path, seqs, sources, cfg: AdaptConfig, progress: bool) -> dict:
    """root -> TrajectoryLabels of every sequence (computed, or read back from OUT/labels)."""
    from bevfg.pipeline.pseudo_labels import sequence_labels

    labels = {}
    for k, (seq, src) in enumerate(zip(seqs, sources, strict=True)):
        path = _labels_path(out, k, seq)
        lab = _load_labels(path, seq, src)
        if lab is None:
            t0 = time.perf_counter()
            lab = sequence_labels(seq, src, cfg.label, progress)
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, poses=lab.poses, step_weight=lab.step_weight, source=src.value, root=str(seq.root))
            print(f"{seq.root}: {src.value} labels, {int((lab.step_weight > 0).sum())}/{len(lab.step_weight)} "
                  f"steps weighted > 0 ({time.perf_counter() - t0:.1f} s)")  # fmt: skip
        labels[str(seq.root)] = lab
    return labels


# ----------------------------------------------------------------------------- scoring


def pseudo_errors(ckpt: Path, seqs, pseudo: PseudoTargets, pairs: np.ndarray, device="cpu", batch: int = 8) -> dict:
    """Errors of checkpoint ``ckpt`` against the pseudo-labels on ``pairs`` (P, 3) rows (sequence, i, j).

    Weighted by the pairs' label weights: the mean translation error (m), the translation error in
    % of the labelled step (moving pairs, > 0.1 m), the mean yaw error (deg) and the forward-scale
    ratio ``sum w x_est / sum w x_label`` over pairs that move forward more than 0.5 m.
    """
    import torch

    from network.checkpoint import model_from_checkpoint
    from network.dataset import FrameStore
    from network.pairs import pair_targets

    model, _ = model_from_checkpoint(ckpt, camera=seqs[0].camera, map_location=device)
    store = FrameStore(seqs, model.cfg, augment=False, camera=model.camera)
    labs = [pseudo.of(s) for s in seqs]
    tgt = np.concatenate([pair_targets(labs[s].poses, np.array([[i, j]])) for s, i, j in pairs])
    w = np.array([labs[s].pair_weights(np.array([[i, j]]))[0] for s, i, j in pairs])
    est = []
    with torch.no_grad():
        for b in range(0, len(pairs), batch):
            rows = pairs[b : b + batch]
            img_i, img_j = store.batch(rows, augment_seed=None, device=device)
            att = (
                store.attitude_batch(rows, device, source=pseudo.attitude_source)
                if model.cfg.attitude == "given"
                else None
            )
            est.append(model(img_i, img_j, attitude=att).T_ij.double().cpu().numpy())
    est = np.concatenate(est)
    err = np.linalg.norm(est[:, :2, 2] - tgt[:, :2, 2], axis=1)
    length = np.linalg.norm(tgt[:, :2, 2], axis=1)
    d_yaw = np.arctan2(est[:, 1, 0], est[:, 0, 0]) - np.arctan2(tgt[:, 1, 0], tgt[:, 0, 0])
    yaw = np.abs(np.angle(np.exp(1j * d_yaw)))
    moving, fwd = length > 0.1, tgt[:, 0, 2] > 0.5
    return {
        "pairs": len(pairs),
        "trans_err_m": float(np.sum(w * err) / np.sum(w)),
        "trans_err_pct": float(100 * np.sum((w * err)[moving]) / max(np.sum((w * length)[moving]), 1e-9)),
        "yaw_err_deg": float(np.rad2deg(np.sum(w * yaw) / np.sum(w))),
        "forward_ratio": float(np.sum((w * est[:, 0, 2])[fwd]) / max(np.sum((w * tgt[:, 0, 2])[fwd]), 1e-9)),
    }


def _eval_pairs(seqs, pseudo: PseudoTargets, pairs_cfg: PairConfig, cfg: AdaptConfig) -> np.ndarray:
    """The fixed scoring pairs: drawn as training pairs are, from the labels' pools, with their own seed."""
    from network.pairs import build_pools, sample_epoch

    pools = [pseudo.of(s).restrict(build_pools(pseudo.of(s).poses, pairs_cfg)) for s in seqs]
    return sample_epoch(pools, cfg.eval_pairs, pairs_cfg, cfg.seed + 7919, 0)


# ----------------------------------------------------------------------------- the run


@dataclass(frozen=True)
class AdaptResult:
    """What :func:`adapt` wrote: the model directory and the record in its card's ``adapted`` entry."""

    out: Path
    record: dict


def _train_config(cfg: AdaptConfig, src: dict, roots: list[str], run_dir: Path, network_yaml: Path, ckpt: Path):
    """The :class:`network.train_config.TrainConfig` of the fine-tuning: one epoch of ``steps`` batches."""
    from network.train_config import TrainConfig

    src_cfg = src.get("train_config") or {}
    src_optim, src_data = src_cfg.get("optim") or {}, src_cfg.get("data") or {}
    pairs = to_dict(cfg.pairs) if cfg.pairs is not None else src_data.get("pairs") or to_dict(PairConfig())
    match_ce = src_optim.get("match_ce_weight", 0.0) if cfg.match_ce_weight is None else cfg.match_ce_weight
    optim = {
        "batch_size": cfg.batch_size,
        "lr": cfg.lr,
        "weight_decay": cfg.weight_decay,
        "lr_decay": 1.0,
        "grad_clip": cfg.grad_clip,
        "epochs": 1,
        "max_steps": cfg.steps,
        "time_budget_min": cfg.time_budget_min,
        "alpha": cfg.alpha,
        "match_ce_weight": match_ce,
        "match_weight": src_optim.get("match_weight", 0.0),
        "attitude_weight": src_optim.get("attitude_weight", 0.0),
    }
    data = {"train": roots, "val": [], "pairs": pairs, "pairs_per_epoch": cfg.steps * cfg.batch_size}
    run = {"seed": cfg.seed, "out": str(run_dir), "checkpoint_every": cfg.checkpoint_every, "val_every": 0}
    run.update(log_every=5, device=cfg.device, threads=cfg.threads, use_valid=src_cfg.get("use_valid", True))
    return from_dict(
        TrainConfig,
        {
            "network": str(network_yaml),
            "init_from": str(ckpt),
            "data": {**data, "augment": cfg.augment},
            "optim": optim,
            **run,
        },
        "adapt",
    )


def _check_sequences(seqs, net_cfg, sources) -> None:
    """Refuse, before any work, sequences the labels or a levelled network cannot use."""
    for seq, src in zip(seqs, sources, strict=True):
        check_labels_possible(seq, src)
        if net_cfg.attitude == "given" and (seq.imu is None or not seq.imu.three_axis):
            raise BevfgError(
                f"{seq.root}: the model lifts each frame at the body's pitch and roll and the sequence has no "
                "three-axis IMU log to integrate them from; adapt the image-only model instead"
            )


def _record(out: Path, model, seqs, sources, cfg: AdaptConfig) -> dict:
    """The run's record (OUT/adapt.json); an OUT holding another adaptation is refused."""
    record = {
        "from": str(model),
        "sequences": [str(s.root) for s in seqs],
        "labels": {str(s.root): src.value for s, src in zip(seqs, sources, strict=True)},
        "config": to_dict(cfg),
        "ground_truth_used": False,
    }
    path = out / "adapt.json"
    if path.is_file():
        old = json.loads(path.read_text())
        for key in ("from", "sequences", "labels"):
            if old.get(key) != record[key]:
                raise BevfgError(
                    f"{path}: OUT holds an adaptation with other {key} ({old.get(key)}); give another --out, "
                    "or --fresh to start over"
                )
        record["before"] = old.get("before")
    return record


def adapt(model, seq_specs, out, cfg: AdaptConfig = AdaptConfig(), progress: bool = True) -> AdaptResult:
    """Fine-tune ``model`` on the sequences ``seq_specs`` with pseudo-labels; write the model directory ``out``.

    Resumes from ``out/train/last.ckpt`` when it exists. Never reads the sequences' ground truth.
    """
    from network.checkpoint import load_checkpoint
    from network.config import NetworkConfig
    from network.dataset import open_training_sequences
    from network.package import package_model
    from network.train import train

    out = Path(out)
    ckpt_path, src_card = source_checkpoint(model)
    src = load_checkpoint(ckpt_path)
    net_cfg = from_dict(NetworkConfig, src["network_config"], f"{ckpt_path}:network_config")
    seqs = open_training_sequences(seq_specs, "SEQ", need_gt=False)
    sources = [resolve_source(s, cfg.labels) for s in seqs]
    _check_sequences(seqs, net_cfg, sources)
    record = _record(out, model, seqs, sources, cfg)
    run_dir = out / "train"
    run_dir.mkdir(parents=True, exist_ok=True)
    network_yaml = save_config(net_cfg, run_dir / "source_network.yaml")
    tcfg = _train_config(cfg, src, record["sequences"], run_dir, network_yaml, ckpt_path)
    pseudo = PseudoTargets(_labels(out, seqs, sources, cfg, progress), attitude_source="imu")
    eval_pairs = _eval_pairs(seqs, pseudo, tcfg.data.pairs, cfg)
    if record.get("before") is None:
        record["before"] = pseudo_errors(ckpt_path, seqs, pseudo, eval_pairs)
        atomic_write_text(out / "adapt.json", json.dumps(record, indent=2) + "\n")
    final = train(tcfg, resume=True, progress=progress, pseudo=pseudo)
    state = load_checkpoint(final)["state"]
    record.update(after=pseudo_errors(final, seqs, pseudo, eval_pairs), steps=state["step"],
                  train_seconds=round(state["train_seconds"], 1), source_name=src_card.get("name"))  # fmt: skip
    atomic_write_text(out / "adapt.json", json.dumps(record, indent=2) + "\n")
    extra = {"adapted": record, "recommended_stride": int(src_card.get("recommended_stride", 1))}
    package_model(final, out, extra_card=extra, onnx=cfg.onnx)
    return AdaptResult(out, record)
