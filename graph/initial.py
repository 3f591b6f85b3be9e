"""Initial values of new poses (pure numpy): the consensus of predictions, constant velocity.

A new frame's linearisation point matters: a gross outlier edge taken as the initial
X(k) is a point from which a redescending kernel (Cauchy) cannot recover. So each visual
edge's prediction is scored by how many voters (the other predictions, the wheel
increment, a constant-velocity step) agree with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bevfg.geometry import se2_exp, se2_inverse, se2_log

__all__ = ["consensus", "velocity_step"]

#: Squared Mahalanobis distance (3 sigma) within which a voter agrees with a prediction.
_AGREE_D2 = 9.0


def consensus(preds: Sequence[np.ndarray], voters: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The prediction that most voters agree with.

    Args:
        preds: p candidate (3, 3) SE(2) poses.
        voters: v pairs (pose (3, 3), information (3, 3) in its local tangent).
    Returns:
        the (3, 3) prediction with most voters within 3 sigma (whitened by the voter's
        information), ties broken by the least sum of squared distances capped at 9.
    """
    P = np.array(preds)  # (p, 3, 3)
    V = np.array([v for v, _ in voters])  # (v, 3, 3)
    W = np.array([w for _, w in voters])  # (v, 3, 3) information matrices
    r = se2_log(se2_inverse(V)[None] @ P[:, None])  # (p, v, 3) residual of each prediction
    d2 = np.einsum("pvi,vij,pvj->pv", r, W, r)  # (p, v) squared Mahalanobis distances
    inliers = np.sum(d2 < _AGREE_D2, axis=1)
    cost = np.minimum(d2, _AGREE_D2).sum(axis=1)
    best = min(range(len(preds)), key=lambda a: (-inliers[a], cost[a]))
    return preds[best]


def velocity_step(T_wa: np.ndarray, T_wb: np.ndarray, ratio: float) -> np.ndarray:
    """(3, 3) step ``T_bc`` that repeats the last step ``T_ab`` scaled by ``ratio`` in the tangent."""
    return se2_exp(ratio * se2_log(se2_inverse(T_wa) @ T_wb))
