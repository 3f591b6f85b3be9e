"""experiments/diagnoses/ground_alignment_oracle.py: its BEV warp and both aligners recover a rendered motion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bevfg.geometry import se2, se2_xyt
from experiments.diagnoses import ground_alignment_oracle
from tests.bevfg.frontends import synth


@pytest.fixture(scope="module")
def oracle():
    return ground_alignment_oracle


@pytest.fixture(scope="module")
def tex():
    return synth.texture(seed=0)


@pytest.fixture(scope="module")
def camera():
    return synth.test_camera()


def test_oracle_aligners_recover_a_rendered_step(oracle, tex, camera):
    T01 = se2(1.4, 0.1, np.radians(2.0))
    grey = [cv2.cvtColor(synth.render(camera, T, tex), cv2.COLOR_RGB2GRAY) for T in (np.eye(3), T01)]
    (b0, _), (b1, v1) = (oracle.warp_bev(g, camera) for g in grey)
    T, ok, n = oracle.klt_step(b0, b1, v1, np.random.default_rng(0))
    assert ok and n > 50
    err = se2_xyt(np.linalg.inv(T01) @ T)
    assert np.all(np.abs(err[:2]) < 0.02) and abs(err[2]) < np.radians(0.1), err
    T2, ok2 = oracle.ecc_step(b0, b1, v1, T)
    err2 = se2_xyt(np.linalg.inv(T01) @ T2)
    assert ok2 and np.all(np.abs(err2[:2]) < 0.02) and abs(err2[2]) < np.radians(0.1), err2
    # the pixel <-> metre map of a rigid motion is the identity round trip
    A = oracle.GRID.A_body_px
    np.testing.assert_allclose(oracle.px_to_metric(np.linalg.inv(A) @ T01 @ A), T01, atol=1e-12)
