"""Held-out evaluation of a trained network: per-step errors and the chained raw trajectory.

Each frame is encoded once; steps are the poses between frames ``stride`` apart (the raw,
paper-faithful chain, no graph). Used by the forward-motion study and the model card.
"""

from __future__ import annotations

import numpy as np
import torch

from bevfg.eval.steps import StepErrors, chain_steps, gt_steps, step_errors
from bevfg.types import Trajectory
from network.dataset import frame_attitude, gyro_attitude, preprocess, to_tensor


@torch.no_grad()
def predict_steps(
    model, seq, stride: int, device="cpu", batch: int = 8, attitude: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Frames (M,) and predicted steps (M-1, 3, 3) of a sequence at a frame stride.

    ``attitude``: what each frame is lifted at. "true": its ground-truth pitch and roll;
    "gyro": those integrated from a simulated 3-axis gyro (:func:`network.dataset.gyro_attitude`);
    "nominal": the nominal mount (the model's own head is bypassed); "auto": "true" for a
    network with ``attitude: given``, else the model's own (nominal, or its head's estimate).
    """
    model.eval()
    size = (model.cfg.image_width, model.cfg.image_height)
    model.set_camera(seq.camera.resized(*size))
    frames = np.arange(0, len(seq), stride)
    if attitude == "auto":
        attitude = "true" if model.cfg.attitude == "given" else "own"
    sources = {"true": frame_attitude, "gyro": gyro_attitude, "nominal": lambda s, f: np.zeros((len(f), 2))}
    if attitude not in (*sources, "own"):
        raise ValueError(f"attitude must be auto, true, gyro or nominal, got {attitude!r}")
    att_all = sources[attitude](seq, frames) if attitude in sources else None
    maps = []
    for b in range(0, len(frames), batch):
        ids = frames[b : b + batch]
        imgs = np.stack([preprocess(seq.image(int(k)), size) for k in ids])
        att = None if att_all is None else torch.as_tensor(att_all[b : b + batch], dtype=torch.float32, device=device)
        maps.append(model.encode(to_tensor(imgs, device), attitude=att))
    w_pos = torch.cat([m.w_pos for m in maps])
    w_valid = torch.cat([m.w_valid for m in maps])
    desc = torch.cat([m.desc for m in maps])
    from network.model import BEVMaps

    steps = []
    for a in range(0, len(frames) - 1, batch):
        b = min(a + batch, len(frames) - 1)
        mi = BEVMaps(w_pos[a:b], w_valid[a:b], desc[a:b])
        mj = BEVMaps(w_pos[a + 1 : b + 1], w_valid[a + 1 : b + 1], desc[a + 1 : b + 1])
        steps.append(model.match(mi, mj).T_ij.double().cpu().numpy())
    return frames, np.concatenate(steps)


def evaluate_steps(seq, frames: np.ndarray, steps: np.ndarray) -> tuple[StepErrors, Trajectory, Trajectory]:
    """Per-step errors, the chained estimate and the ground truth at the same frames."""
    T_gt = gt_steps(seq.gt_se2, frames)
    est = chain_steps(steps, seq.stamps[frames], frames)
    gt = Trajectory(seq.stamps[frames], seq.gt_se2[frames] @ np.linalg.inv(seq.gt_se2[frames[0]]), frames)
    return step_errors(T_gt, steps), est, gt
