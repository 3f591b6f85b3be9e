"""Validation on labelled clips of any camera during training (``data.real_val``).

Each clip is scored by a copy of the training model built for the clip's own camera (as
``bevfg run`` builds the network for a sequence's camera), on pairs of frames ``gap``
frames apart for each gap of ``data.real_val_gaps``:

- ``scale_ratio``: Σ estimated forward motion / Σ true forward motion (body x) — the
  figure a network that "learned the renderer" gets wrong on real footage (< 1: it
  under-estimates the motion);
- ``step_err_pct``: Σ |translation error| / Σ |true translation| (%), over pairs that move;
- ``yaw_err_deg``: mean |yaw error| (degrees);
- ``true_fwd_m``: the mean true forward motion of the pairs (metres): beyond the network's
  match window (``window_m``) and its training pairs' ``max_m`` no weights can find the motion.

Frames are encoded once per validation, and only frames on the grid of the gaps'
greatest common divisor; a clip with more grid frames than ``real_val_frames`` is scored
on short runs of grid frames spread evenly over it (every run long enough for the longest
gap), so a validation costs about ``real_val_frames`` encodings per clip. The preprocessed
images are read once and kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from network.checkpoint import build_model
from network.dataset import ATTITUDE_SOURCES, input_camera, open_training_sequences, preprocess, to_tensor
from network.model import BEVMaps

__all__ = ["RealClip", "clip_frames", "format_rows", "gap_pairs", "open_real_clips", "score_pairs", "validate_real"]


@dataclass
class RealClip:
    """One validation clip: its sequence, the frames scored, their images and the model copy at its camera."""

    name: str
    seq: object  # bevfg.data.Sequence
    frames: np.ndarray  # (M,) frame indices encoded at each validation
    images: np.ndarray  # (M, H, W, 3) uint8 at the network input
    attitude: np.ndarray | None  # (M, 2) pitch, roll (network attitude: given), else None
    model: torch.nn.Module  # the network built for the clip's camera (weights copied in at each validation)


def clip_frames(n: int, gaps, max_frames: int) -> np.ndarray:
    """Frames (M,) of an ``n``-frame clip to encode for pairs at ``gaps``.

    The grid of multiples of ``gcd(gaps)``; when it has more than ``max_frames`` frames (> 0),
    runs of ``max(gaps) / gcd + 1`` consecutive grid frames, as many as fit, spread evenly.
    """
    step = math.gcd(*[int(g) for g in gaps])
    grid = np.arange(0, n, step)
    if max_frames <= 0 or len(grid) <= max_frames:
        return grid
    run = max(gaps) // step + 1
    n_runs = max(1, max_frames // run)
    starts = np.linspace(0, len(grid) - run, n_runs).round().astype(int)
    return np.unique(np.concatenate([grid[s : s + run] for s in starts]))


def gap_pairs(frames: np.ndarray, gap: int) -> np.ndarray:
    """Index pairs (P, 2) into ``frames`` (M,) of every two frames exactly ``gap`` apart."""
    pos = {int(f): k for k, f in enumerate(frames)}
    return np.array([(k, pos[int(f) + gap]) for k, f in enumerate(frames) if int(f) + gap in pos], dtype=np.int64)


def _name(root: Path, taken: set) -> str:
    name = Path(root).name
    while name in taken:
        name = f"{Path(root).parent.name}/{name}"
        root = Path(root).parent
    taken.add(name)
    return name


def open_real_clips(specs, net_cfg, gaps, max_frames: int, use_valid: bool = True) -> list[RealClip]:
    """Open the clips of ``specs`` (as ``data.train``: sequence dirs, roots, globs; ground truth needed)."""
    clips, taken = [], set()
    for seq in open_training_sequences(specs, "data.real_val"):
        frames = clip_frames(len(seq), gaps, max_frames)
        size = (net_cfg.image_width, net_cfg.image_height)
        images = np.stack([preprocess(seq.image(int(k)), size, net_cfg.crop_top) for k in frames])
        att = ATTITUDE_SOURCES["true"](seq, frames) if net_cfg.attitude == "given" else None
        model = build_model(net_cfg, input_camera(seq.camera, net_cfg))
        model.use_valid = use_valid
        clips.append(RealClip(_name(seq.root, taken), seq, frames, images, att, model.eval()))
    return clips


def score_pairs(est: np.ndarray, gt: np.ndarray) -> dict:
    """Scale ratio, step error %, yaw error and mean true forward motion of estimated steps (P, 3, 3) against
    the true ones (P, 3, 3)."""
    t_err = np.linalg.norm(est[:, :2, 2] - gt[:, :2, 2], axis=1)
    t_len = np.linalg.norm(gt[:, :2, 2], axis=1)
    moving = t_len > 0.1
    d_yaw = np.arctan2(est[:, 1, 0], est[:, 0, 0]) - np.arctan2(gt[:, 1, 0], gt[:, 0, 0])
    fwd = float(np.sum(gt[:, 0, 2]))
    return {
        "pairs": len(gt),
        "true_fwd_m": fwd / max(len(gt), 1),
        "scale_ratio": float(np.sum(est[:, 0, 2]) / fwd) if abs(fwd) > 1e-6 else math.nan,
        "step_err_pct": float(100 * t_err[moving].sum() / t_len[moving].sum()) if moving.any() else math.nan,
        "yaw_err_deg": float(np.rad2deg(np.abs(np.angle(np.exp(1j * d_yaw))).mean())),
    }


@torch.no_grad()
def _clip_rows(model, clip: RealClip, gaps, device, batch: int) -> list[dict]:
    from network.pairs import pair_targets

    net = clip.model.to(device)
    net.load_state_dict(model.state_dict())
    net.eval()
    maps = []
    for b in range(0, len(clip.frames), batch):
        x = to_tensor(clip.images[b : b + batch], device)
        att = None if clip.attitude is None else torch.as_tensor(clip.attitude[b : b + batch], device=device)
        maps.append(net.encode(x, attitude=None if att is None else att.float()))
    w_pos, w_valid, desc = (torch.cat([getattr(m, f) for m in maps]) for f in ("w_pos", "w_valid", "desc"))
    rows = []
    for gap in gaps:
        idx = gap_pairs(clip.frames, int(gap))
        if len(idx) == 0:
            continue
        est = []
        for b in range(0, len(idx), batch):
            i, j = idx[b : b + batch, 0], idx[b : b + batch, 1]
            mi, mj = BEVMaps(w_pos[i], w_valid[i], desc[i]), BEVMaps(w_pos[j], w_valid[j], desc[j])
            est.append(net.match(mi, mj).T_ij.double().cpu().numpy())
        gt = pair_targets(clip.seq.gt_se2, clip.frames[idx])
        rows.append({"clip": clip.name, "gap": int(gap), **score_pairs(np.concatenate(est), gt)})
    return rows


def validate_real(model, clips: list[RealClip], gaps, device, batch: int = 8) -> list[dict]:
    """One row per clip and gap: clip, gap, pairs, scale_ratio, step_err_pct, yaw_err_deg (the model untouched)."""
    was_training = model.training
    rows = [r for c in clips for r in _clip_rows(model, c, gaps, device, batch)]
    model.train(was_training)
    return rows


_COLUMNS = (("scale_ratio", ".2f"), ("step_err_pct", ".0f"), ("yaw_err_deg", ".2f"))


def format_rows(rows: list[dict]) -> str:
    """The rows in one line per clip: ``name  scale a/b/c  err x/y/z %  yaw u/v/w°`` over its gaps."""
    out = []
    for name in dict.fromkeys(r["clip"] for r in rows):
        rs = [r for r in rows if r["clip"] == name]
        gaps = "/".join(str(r["gap"]) for r in rs)
        scale, err, yaw = ("/".join(format(r[k], fmt) for r in rs) for k, fmt in _COLUMNS)
        out.append(f"{name} (gaps {gaps}): scale {scale}  err {err} %  yaw {yaw}°")
    return "\n".join(out)
