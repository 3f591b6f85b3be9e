"""The chained online and fixed-lag outputs (pure numpy): steps of the solves, their headings.

An output pose taken as each frame's own estimate carries every revision of the past
into the output's steps: with a gyro bias state, each solve bends the heading history
of the whole drive, and the window moves sideways by decimetres between solves at
motorway speed (docs/graph.md, "The online output"). A chained output instead moves the
previous output pose by the step into the new frame of the solve that outputs it, and
takes that solve's heading (so a heading corrected later is not kept wrong, as chaining
whole poses would keep it). The online output also takes in how that solve reshaped the
window: the move of the previous frame relative to the window's oldest frame since the
previous solve. What it leaves out is the move of the window as a whole.
"""

from __future__ import annotations

import numpy as np

from bevfg.geometry import se2, se2_relative, se2_xyt

__all__ = ["chain_step", "chained", "window_shift"]


def chain_step(T_prev: np.ndarray, T_step: np.ndarray, theta: float, shift=(0.0, 0.0)) -> np.ndarray:
    """The next chained output pose.

    Args:
        T_prev: (3, 3) SE(2) previous output pose ``T_wp``.
        T_step: (3, 3) SE(2) step ``T_pk`` of the solve that outputs frame k.
        theta: that solve's heading of frame k, rad.
        shift: (2,) world-frame move added to the position, m (:func:`window_shift`).
    Returns:
        (3, 3) SE(2) pose at ``T_prev``'s position moved by ``T_step``'s translation in
        ``T_prev``'s frame and by ``shift``, with heading ``theta``.
    """
    t = (np.asarray(T_prev, dtype=np.float64) @ np.asarray(T_step, dtype=np.float64))[:2, 2] + np.asarray(shift)
    return se2(t[0], t[1], theta)


def window_shift(T_o_before: np.ndarray, T_p_before: np.ndarray, T_o: np.ndarray, T_p: np.ndarray) -> np.ndarray:
    """(2,) move of frame p relative to frame o between two solves, world-frame in the later one, m.

    Args:
        T_o_before, T_p_before: (3, 3) SE(2) the earlier solve's ``T_wo``, ``T_wp``.
        T_o, T_p: (3, 3) SE(2) the later solve's.
    Returns:
        ``R_o (t_op - t_op_before)``: how the later solve moved p within the window seen
        from o, not how it moved o (the window as a whole).
    """
    d = se2_relative(T_o, T_p)[:2, 2] - se2_relative(T_o_before, T_p_before)[:2, 2]
    return np.asarray(T_o, dtype=np.float64)[:2, :2] @ d


def chained(estimates: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(N, 3, 3) chained output of N frames.

    Args:
        estimates: (N, 3, 3) each frame's estimate in the solve that outputs it (its heading
            is the output's heading; the first pose is the output's first pose).
        steps: (N - 1, 3, 3) the step from frame k - 1 to frame k to chain (of the solve that
            outputs k, or for the fixed-lag output of the one in which k - 1 left the window).
    """
    E = np.asarray(estimates, dtype=np.float64)
    out = [E[0]]
    for k in range(1, len(E)):
        out.append(chain_step(out[-1], steps[k - 1], float(se2_xyt(E[k])[2])))
    return np.array(out).reshape(-1, 3, 3)
