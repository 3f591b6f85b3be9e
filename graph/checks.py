"""Which measurements the smoother uses: shapes, finiteness, SE(2), SPD, stamps, K.

Each ``*_rejection`` check returns None for a usable measurement, else a
:class:`~graph.records.Rejection` naming the ``SmootherStats`` counter it counts in and
the reason recorded with it. The ``screen_*`` functions run the checks of one frame's
measurements and count, record and warn about the rejected ones in a
:class:`~graph.records.Ledger`; which frames a visual edge may start from depends on the
window, so the smoother passes that check in.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from bevfg.types import RelativePose
from graph.config import GraphConfig, VisualNoiseConfig, WheelNoiseConfig
from graph.measurements import GyroIncrement, WheelIncrement
from graph.noise import spd, visual_covariance, wheel_covariance
from graph.records import Ledger, Rejection

__all__ = [
    "gyro_rejection",
    "is_se2",
    "screen_gyro",
    "screen_visual",
    "screen_wheel",
    "visual_cov_rejection",
    "visual_pose_rejection",
    "wheel_rejection",
]

#: Tolerance on |R^T R - I| and on the last row of a measured SE(2) matrix.
_RIGID_TOL = 1e-6


def is_se2(T: np.ndarray) -> bool:
    """Whether ``T`` is a (3, 3) SE(2) matrix: rotation block orthonormal with det > 0, last row (0, 0, 1)."""
    if T.shape != (3, 3):
        return False
    R = T[:2, :2]
    return (
        np.abs(R.T @ R - np.eye(2)).max() < _RIGID_TOL
        and np.linalg.det(R) > 0
        and np.abs(T[2] - (0.0, 0.0, 1.0)).max() < _RIGID_TOL
    )


def visual_pose_rejection(i: int, j: int, T: np.ndarray, ok: bool) -> Rejection | None:
    """The relative pose ``T`` (any shape) of visual edge (i, j) and its front end's ``ok`` flag."""
    if T.shape != (3, 3) or not np.all(np.isfinite(T)):
        return Rejection("rejected_nonfinite", f"edge ({i}, {j}): non-finite or malformed T_ij")
    if not ok:
        return Rejection("rejected_not_ok", f"edge ({i}, {j}): front end flagged it degenerate (ok=False)")
    if not is_se2(T):
        return Rejection("rejected_bad_pose", f"edge ({i}, {j}): T_ij is not an SE(2) matrix")
    return None


def visual_cov_rejection(i: int, j: int, e: RelativePose, vc: VisualNoiseConfig) -> Rejection | None:
    """The stated covariance of visual edge (i, j), and the noise covariance built from it."""
    if e.cov is not None:
        cov = np.asarray(e.cov, dtype=np.float64)
        if cov.shape != (3, 3):
            return Rejection("rejected_bad_cov", f"edge ({i}, {j}): covariance has shape {cov.shape}, expected (3, 3)")
        if not np.all(np.isfinite(cov)):
            return Rejection("rejected_nonfinite", f"edge ({i}, {j}): non-finite covariance")
    if spd(visual_covariance(e, vc)) is None:
        return Rejection("rejected_bad_cov", f"edge ({i}, {j}): covariance is not positive definite")
    return None


def wheel_rejection(wheel: WheelIncrement, wc: WheelNoiseConfig, stamp_ok: bool) -> Rejection | None:
    """A wheel increment; ``stamp_ok`` says whether both frame stamps of its interval are trusted."""
    T, cov = np.asarray(wheel.T_ij, dtype=np.float64), np.asarray(wheel.cov, dtype=np.float64)
    if T.shape != (3, 3) or cov.shape != (3, 3) or not (np.all(np.isfinite(T)) and np.all(np.isfinite(cov))):
        return Rejection("rejected_nonfinite", "non-finite or malformed wheel increment")
    if not stamp_ok:
        return Rejection("rejected_index", "wheel interval next to a bad frame stamp is meaningless")
    if not is_se2(T):
        return Rejection("rejected_bad_pose", "wheel T_ij is not an SE(2) matrix")
    if spd(wheel_covariance(wheel, wc)) is None:
        return Rejection("rejected_bad_cov", "wheel covariance is not positive definite")
    return None


def gyro_rejection(gyro: GyroIncrement, stamp_ok: bool) -> Rejection | None:
    """A gyro increment; ``stamp_ok`` as :func:`wheel_rejection`."""
    if not (np.isfinite(gyro.dtheta) and np.isfinite(gyro.var)):
        return Rejection("rejected_nonfinite", "non-finite gyro increment")
    if gyro.var < 0:
        return Rejection("rejected_bad_cov", f"negative gyro variance {gyro.var}")
    if not stamp_ok:
        return Rejection("rejected_index", "gyro interval next to a bad frame stamp is meaningless")
    return None


def screen_visual(
    k: int,
    edges: Iterable[RelativePose],
    window_rejection: Callable[[int, int], Rejection | None],
    cfg: GraphConfig,
    ledger: Ledger,
) -> list[RelativePose]:
    """Valid visual edges into frame k, most recent first, at most K (``max_visual_edges``).

    ``window_rejection(i, j)`` says whether edge (i, j) ends at frame k and starts in the
    window; the first of two edges from the same frame is used.
    """
    good: dict[int, RelativePose] = {}
    for e in edges:
        i, j = int(e.i), int(e.j)
        T = np.asarray(e.T_ij, dtype=np.float64)
        if not cfg.sensors.visual:
            ledger.count(i, j, "visual", Rejection("ignored_by_config", "visual edges switched off (sensors.visual)"))
            continue
        twice = Rejection("rejected_index", f"edge ({i}, {j}) given twice; the first one is used")
        rejection = (
            window_rejection(i, j)
            or visual_pose_rejection(i, j, T, e.ok)
            or (twice if i in good else None)
            or visual_cov_rejection(i, j, e, cfg.visual)
        )
        if rejection:
            ledger.reject(k, i, j, "visual", rejection, "visual ")
        else:
            good[i] = e
    ordered = [good[i] for i in sorted(good, reverse=True)]
    K = cfg.max_visual_edges
    for e in ordered[K:]:
        ledger.count(e.i, e.j, "visual", Rejection("dropped_over_k", f"beyond the K={K} most recent edges"))
    return ordered[:K]


def screen_wheel(
    k: int, kp: int, wheel: WheelIncrement | None, wc: WheelNoiseConfig, stamp_ok: bool, ledger: Ledger
) -> WheelIncrement | None:
    """The wheel increment from frame kp to k if it is usable, else None."""
    if wheel is None:
        return None
    rejection = wheel_rejection(wheel, wc, stamp_ok)
    if rejection:
        ledger.reject(k, kp, k, "wheel", rejection)
        return None
    return wheel


def screen_gyro(
    k: int, kp: int, gyro: GyroIncrement | None, cfg: GraphConfig, stamp_ok: bool, ledger: Ledger
) -> GyroIncrement | None:
    """The gyro increment from frame kp to k if it is usable and ``sensors.gyro`` is on, else None."""
    if gyro is None:
        return None
    if not cfg.sensors.gyro:
        ledger.count(kp, k, "gyro", Rejection("ignored_by_config", "gyro switched off (sensors.gyro)"))
        return None
    rejection = gyro_rejection(gyro, stamp_ok)
    if rejection:
        ledger.reject(k, kp, k, "gyro", rejection)
        return None
    return gyro
