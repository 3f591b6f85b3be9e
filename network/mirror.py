"""Left-right mirrored training pairs: the same drive seen in a world reflected across the body's x–z plane.

Every simulated training world keeps its traffic on the right, so the network only ever sees
the road to its left and the verge to its right; a systematic turn per step that depends on
the world (experiments/forward_motion/NOTES.md §22) is what the chained trajectories drift with. A
mirrored pair is a valid, unseen pair: flipping both images left-right shows the world
reflected by ``S = diag(1, -1, 1)`` in the body frame, provided the camera is its own mirror
image (:func:`check_mirror_symmetric`). Its motion is ``S T_ij S`` (x, -y, -θ), its attitude
(pitch, -roll).

Tensors: images (B, 3, H, W), steps (B, 3, 3), attitude (2B, 2) frames i then j, depth
targets (2B, Hf, Wf) frames i then j.
"""

from __future__ import annotations

import numpy as np
import torch

from bevfg.errors import ConfigError
from bevfg.types import Camera

_S_BODY = np.diag([1.0, -1.0, 1.0])  # reflection across the body's x–z plane
_S_CAM = np.diag([-1.0, 1.0, 1.0])  # the image's left-right flip, in the camera frame (x right)


def mirror_se2(T):
    """``S T S`` of SE(2) steps (..., 3, 3) (numpy or torch): (x, y, θ) -> (x, -y, -θ)."""
    S = torch.tensor([1.0, -1.0, 1.0], dtype=T.dtype, device=T.device) if torch.is_tensor(T) else _S_BODY.diagonal()
    return T * S[..., :, None] * S[..., None, :]


def mirror_attitude(att):
    """Body (pitch, roll) (..., 2) of the mirrored world: (pitch, -roll)."""
    if torch.is_tensor(att):
        return att * torch.tensor([1.0, -1.0], dtype=att.dtype, device=att.device)
    return att * np.array([1.0, -1.0])


def check_mirror_symmetric(camera: Camera, where: str, px_tol: float = 0.5, m_tol: float = 1e-3) -> None:
    """Raise a ConfigError unless a left-right flipped image is this camera's view of the mirrored world.

    That needs the principal point on the image's centre column (``cx = (W - 1) / 2``, within
    ``px_tol`` pixels: each pixel off turns the mirrored camera by 2/f rad) and the camera on
    the body's x–z plane, looking along it (``S R_bc S_cam = R_bc``, ``t_y = 0`` within ``m_tol``).
    """
    K, T = np.asarray(camera.K, dtype=np.float64), np.asarray(camera.T_body_cam, dtype=np.float64)
    centre = (camera.width - 1) / 2.0
    if abs(K[0, 2] - centre) > px_tol:
        raise ConfigError(
            f"{where}: mirrored pairs need the principal point on the image's centre column, but cx = "
            f"{K[0, 2]:.2f} px and (W - 1) / 2 = {centre:.2f} px; set data.mirror_prob: 0 for this camera"
        )
    R, t = T[:3, :3], T[:3, 3]
    if not (np.allclose(_S_BODY @ R @ _S_CAM, R, atol=1e-3) and abs(t[1]) <= m_tol):
        raise ConfigError(
            f"{where}: mirrored pairs need a camera on the body's centre plane looking along it (no yaw or "
            f"roll in its mount), but T_body_cam has t_y = {t[1]:.3f} m, R = {np.round(R, 4).tolist()}; "
            "set data.mirror_prob: 0 for this camera"
        )


def mirror_flags(n: int, prob: float, seed) -> np.ndarray:
    """(n,) bool: which of a batch's pairs to mirror, each with probability ``prob``, a pure function of ``seed``."""
    if not 0.0 <= prob <= 1.0:
        raise ValueError(f"mirror probability must be in [0, 1], got {prob}")
    return np.random.default_rng(seed).random(n) < prob


def mirror_batch(flags: np.ndarray, img_i, img_j, T_ij, attitude=None, depth=None) -> tuple:
    """The flagged pairs (``flags`` (B,) bool) of a batch mirrored; the others as they were.

    Returns ``(img_i, img_j, T_ij, attitude, depth)``, new tensors (``attitude``/``depth`` stay
    None when given None).
    """
    f = torch.as_tensor(np.asarray(flags, dtype=bool), device=img_i.device)
    both = torch.cat([f, f])  # frames i then j
    img_i = torch.where(f[:, None, None, None], img_i.flip(-1), img_i)
    img_j = torch.where(f[:, None, None, None], img_j.flip(-1), img_j)
    T_ij = torch.where(f[:, None, None], mirror_se2(T_ij), T_ij)
    if attitude is not None:
        attitude = torch.where(both[:, None], mirror_attitude(attitude), attitude)
    if depth is not None:
        depth = torch.where(both[:, None, None], depth.flip(-1), depth)
    return img_i, img_j, T_ij, attitude, depth
