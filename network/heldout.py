"""Held-out evaluation of a trained network: per-step errors and the chained raw trajectory.

Each frame is encoded once; steps are the poses between frames ``stride`` apart (the raw,
paper-faithful chain, no graph). Used by the forward-motion study and the model card.
"""

from __future__ import annotations

import numpy as np
import torch

from bevfg.eval.steps import StepErrors, chain_steps, gt_steps, step_errors
from bevfg.types import Trajectory
from network.dataset import ATTITUDE_SOURCES, input_camera, preprocess, to_tensor
from network.model import BEVMaps


@torch.no_grad()
def encode_frames(
    model, seq, frames, attitude: np.ndarray | None = None, device="cpu", batch: int = 8, flip: bool = False
) -> BEVMaps:
    """BEV maps of ``frames`` (M,) of a sequence, ``batch`` at a time (the model's camera must be set).

    ``attitude``: (M, 2) pitch, roll the frames are lifted at (None: the model's own choice).
    ``flip``: mirror the images left-right. The maps carry the attitude head's estimates, if any.
    """
    size = (model.cfg.image_width, model.cfg.image_height)
    maps = []
    for b in range(0, len(frames), batch):
        ids = frames[b : b + batch]
        x = to_tensor(np.stack([preprocess(seq.image(int(k)), size, model.cfg.crop_top) for k in ids]), device)
        att = None if attitude is None else torch.as_tensor(attitude[b : b + batch], dtype=torch.float32, device=device)
        maps.append(model.encode(x.flip(-1) if flip else x, attitude=att))
    heads = [m.attitude for m in maps if m.attitude is not None]
    return BEVMaps(
        *[torch.cat([getattr(m, f) for m in maps]) for f in ("w_pos", "w_valid", "desc")],
        attitude=torch.cat(heads) if heads else None,
    )


@torch.no_grad()
def consecutive_steps(model, maps: BEVMaps, batch: int = 8) -> np.ndarray:
    """Steps (M-1, 3, 3) between consecutive frames of ``maps`` (M frames), ``model.match``."""
    steps = []
    for a in range(0, len(maps.desc) - 1, batch):
        b = min(a + batch, len(maps.desc) - 1)
        mi = BEVMaps(maps.w_pos[a:b], maps.w_valid[a:b], maps.desc[a:b])
        mj = BEVMaps(maps.w_pos[a + 1 : b + 1], maps.w_valid[a + 1 : b + 1], maps.desc[a + 1 : b + 1])
        steps.append(model.match(mi, mj).T_ij.double().cpu().numpy())
    return np.concatenate(steps)


@torch.no_grad()
def predict_steps(
    model, seq, stride: int, device="cpu", batch: int = 8, attitude: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Frames (M,) and predicted steps (M-1, 3, 3) of a sequence at a frame stride.

    ``attitude``: what each frame is lifted at. "true": its ground-truth pitch and roll;
    "gyro": those integrated from a simulated 3-axis gyro (:func:`network.dataset.gyro_attitude`);
    "imu": those integrated from the sequence's own three-axis IMU log, as ``bevfg run`` does
    (:func:`bevfg.attitude.frame_attitude_from_imu`);
    "nominal": the nominal mount (the model's own head is bypassed); "auto": "true" for a
    network with ``attitude: given``, else the model's own (nominal, or its head's estimate).
    """
    model.eval()
    model.set_camera(input_camera(seq.camera, model.cfg))
    frames = np.arange(0, len(seq), stride)
    if attitude == "auto":
        attitude = "true" if model.cfg.attitude == "given" else "own"
    sources = {**ATTITUDE_SOURCES, "nominal": lambda s, f: np.zeros((len(f), 2))}
    if attitude not in (*sources, "own"):
        raise ValueError(f"attitude must be auto, true, gyro, imu or nominal, got {attitude!r}")
    att = sources[attitude](seq, frames) if attitude in sources else None
    maps = encode_frames(model, seq, frames, att, device, batch)
    return frames, consecutive_steps(model, maps, batch)


def evaluate_steps(seq, frames: np.ndarray, steps: np.ndarray) -> tuple[StepErrors, Trajectory, Trajectory]:
    """Per-step errors, the chained estimate and the ground truth at the same frames."""
    T_gt = gt_steps(seq.gt_se2, frames)
    est = chain_steps(steps, seq.stamps[frames], frames)
    gt = Trajectory(seq.stamps[frames], seq.gt_se2[frames] @ np.linalg.inv(seq.gt_se2[frames[0]]), frames)
    return step_errors(T_gt, steps), est, gt
