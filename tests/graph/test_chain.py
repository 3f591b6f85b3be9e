"""graph.chain: the chained outputs' maths on hand-computed poses."""

from __future__ import annotations

import numpy as np

from bevfg.geometry import se2, se2_relative, se2_xyt
from graph.chain import chain_step, chained, window_shift


def test_chain_step_moves_by_the_step_in_the_previous_frame_and_takes_the_heading():
    # (1, 2) facing +y, a step 3 m forward and 0.5 m left: 3 m along +y, 0.5 m along -x.
    T = chain_step(se2(1.0, 2.0, np.pi / 2), se2(3.0, 0.5, 0.1), 0.7)
    np.testing.assert_allclose(se2_xyt(T), [0.5, 5.0, 0.7], atol=1e-12)


def test_consistent_estimates_chain_to_themselves():
    a = np.linspace(0.0, 2.0, 12)
    E = se2(5 * np.sin(a), 5 * (1 - np.cos(a)), a)
    np.testing.assert_allclose(chained(E, se2_relative(E[:-1], E[1:])), E, atol=1e-12)


def test_a_revised_past_does_not_enter_the_chain():
    # Solve 2 moves frame 1 sideways by 0.4 m (a revision of the past) and steps 1 m forward:
    # the chained frame 2 is 1 m ahead of the output frame 1, not 0.4 m to its side.
    E = se2(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 0.4]), np.zeros(3))
    steps = np.array([se2(1.0, 0.0, 0.0), se2(1.0, 0.0, 0.0)])
    np.testing.assert_allclose(se2_xyt(chained(E, steps)[2]), [2.0, 0.0, 0.0], atol=1e-12)


def test_chain_step_adds_the_shift():
    T = chain_step(se2(1.0, 2.0, 0.0), se2(3.0, 0.0, 0.0), 0.2, shift=(0.1, -0.3))
    np.testing.assert_allclose(se2_xyt(T), [4.1, 1.7, 0.2], atol=1e-12)


def test_window_shift_is_the_move_within_the_window_not_of_it():
    o, p = se2(0.0, 0.0, 0.0), se2(10.0, 0.0, 0.0)
    # The later solve moves and turns the window as a whole (o to (1, 1) facing +y) ...
    o2 = se2(1.0, 1.0, np.pi / 2)
    np.testing.assert_allclose(window_shift(o, p, o2, o2 @ p), [0.0, 0.0], atol=1e-12)
    # ... and moves p 0.5 m to o's left: along -x in the world.
    np.testing.assert_allclose(window_shift(o, p, o2, o2 @ se2(10.0, 0.5, 0.0)), [-0.5, 0.0], atol=1e-12)
