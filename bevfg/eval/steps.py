"""Per-step errors of relative poses, and the no-image baselines of the forward-motion study.

A "step" is the relative pose between two frames a fixed stride apart. These numbers say
whether a front end sees motion at all, which RTE over long segments can hide:

- translation error in % of the step length: ``100 * sum |t_est - t_gt| / sum |t_gt|``
  over the steps that move (|t_gt| > ``min_step_m``);
- yaw error: mean ``|wrap(theta_est - theta_gt)|`` in degrees;
- forward correlation: Pearson correlation of estimated and true forward motion (x);
  a predictor that ignores the images scores 0 or is undefined.

Baselines (``baseline_steps``): zero motion, a constant step equal to the mean training
step (the best predictor that looks at no image), and an oracle that repeats the
previous ground-truth step (a ceiling no image-based method needs to beat).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bevfg.geometry import se2, se2_relative, se2_xyt, wrap_angle
from bevfg.types import Trajectory


@dataclass(frozen=True)
class StepErrors:
    n_steps: int
    trans_err_pct: float  # % of the true step length, moving steps
    trans_err_m: float  # mean |t_est - t_gt|, metres, moving steps
    forward_err_pct: float  # 100 * sum |x_est - x_gt| / sum |x_gt|, moving steps
    yaw_err_deg: float  # mean |wrap(theta_est - theta_gt)|, all steps
    forward_corr: float  # Pearson correlation of x_est and x_gt (NaN if either is constant)
    mean_step_m: float  # mean true step length

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()}


def gt_steps(poses: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """True relative poses (M-1, 3, 3) between consecutive selected frames of SE(2) poses (N, 3, 3)."""
    return se2_relative(poses[frames[:-1]], poses[frames[1:]])


def step_errors(T_gt: np.ndarray, T_est: np.ndarray, min_step_m: float = 0.05) -> StepErrors:
    """Errors of estimated steps (M, 3, 3) against the truth (M, 3, 3)."""
    T_gt, T_est = np.asarray(T_gt), np.asarray(T_est)
    if T_gt.shape != T_est.shape or T_gt.ndim != 3:
        raise ValueError(f"step arrays must match, got {T_gt.shape} and {T_est.shape}")
    g, e = se2_xyt(T_gt), se2_xyt(T_est)
    length = np.linalg.norm(g[:, :2], axis=1)
    moving = length > min_step_m
    dt = np.linalg.norm(e[:, :2] - g[:, :2], axis=1)
    denom = max(float(length[moving].sum()), 1e-12)
    fwd_denom = max(float(np.abs(g[moving, 0]).sum()), 1e-12)
    x_e, x_g = e[:, 0], g[:, 0]
    corr = float(np.corrcoef(x_e, x_g)[0, 1]) if np.std(x_e) > 1e-9 and np.std(x_g) > 1e-9 else float("nan")
    return StepErrors(
        n_steps=len(T_gt),
        trans_err_pct=float(100 * dt[moving].sum() / denom),
        trans_err_m=float(dt[moving].mean()) if moving.any() else float("nan"),
        forward_err_pct=float(100 * np.abs(x_e - x_g)[moving].sum() / fwd_denom),
        yaw_err_deg=float(np.rad2deg(np.abs(wrap_angle(e[:, 2] - g[:, 2])).mean())),
        forward_corr=corr,
        mean_step_m=float(length.mean()),
    )


def chain_steps(steps: np.ndarray, stamps: np.ndarray, frame_ids: np.ndarray | None = None) -> Trajectory:
    """Chain relative steps (M-1, 3, 3) into a trajectory of M poses starting at the identity."""
    poses = [np.eye(3)]
    for T in steps:
        poses.append(poses[-1] @ T)
    return Trajectory(stamps, np.stack(poses), frame_ids)


def mean_step(training_steps: list[np.ndarray]) -> np.ndarray:
    """The mean training step (3, 3): mean x, y, theta over every training step."""
    xyt = np.concatenate([se2_xyt(s) for s in training_steps])
    m = xyt.mean(axis=0)
    return se2(m[0], m[1], m[2])


def baseline_steps(kind: str, T_gt: np.ndarray, mean: np.ndarray | None = None) -> np.ndarray:
    """Steps (M, 3, 3) predicted by a no-image baseline: "zero", "constant" or "oracle_prev"."""
    M = len(T_gt)
    if kind == "zero":
        return np.tile(np.eye(3), (M, 1, 1))
    if kind == "constant":
        if mean is None:
            raise ValueError("the constant-step baseline needs the mean training step")
        return np.tile(mean, (M, 1, 1))
    if kind == "oracle_prev":
        return np.concatenate([np.eye(3)[None], T_gt[:-1]]) if M else T_gt
    raise ValueError(f"unknown baseline {kind!r} (zero, constant, oracle_prev)")
