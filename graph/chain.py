"""The chained online and fixed-lag outputs (pure numpy): steps of the solves, their headings.

An output pose taken as each frame's own estimate carries every revision of the past
into the output's steps: with a gyro bias state, each solve bends the heading history
of the whole drive, and the newest pose moves sideways by decimetres between solves
(docs/graph.md, "The online output"). A chained output instead moves the previous output
pose by the step into the new frame of the solve that outputs it, and takes that solve's
heading: its steps are the solves' steps, its headings are the solves' headings (so a
heading corrected later is not kept wrong, as chaining whole poses would keep it), and
only the sideways shift of the past, which later solves would bring, is left out.
"""

from __future__ import annotations

import numpy as np

from bevfg.geometry import se2, se2_xyt

__all__ = ["chain_step", "chained"]


def chain_step(T_prev: np.ndarray, T_step: np.ndarray, theta: float) -> np.ndarray:
    """The next chained output pose.

    Args:
        T_prev: (3, 3) SE(2) previous output pose ``T_wp``.
        T_step: (3, 3) SE(2) step ``T_pk`` of the solve that outputs frame k.
        theta: that solve's heading of frame k, rad.
    Returns:
        (3, 3) SE(2) pose at ``T_prev``'s position moved by ``T_step``'s translation in
        ``T_prev``'s frame, with heading ``theta``.
    """
    t = (np.asarray(T_prev, dtype=np.float64) @ np.asarray(T_step, dtype=np.float64))[:2, 2]
    return se2(t[0], t[1], theta)


def chained(estimates: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(N, 3, 3) chained output of N frames.

    Args:
        estimates: (N, 3, 3) each frame's estimate in the solve that outputs it (its heading
            is the output's heading; the first pose is the output's first pose).
        steps: (N - 1, 3, 3) step from frame k - 1 to frame k in the solve that outputs k.
    """
    E = np.asarray(estimates, dtype=np.float64)
    out = [E[0]]
    for k in range(1, len(E)):
        out.append(chain_step(out[-1], steps[k - 1], float(se2_xyt(E[k])[2])))
    return np.array(out).reshape(-1, 3, 3)
