"""Rendered test frames shared by the front-end tests (rendered once per session)."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.geometry import pitched, se2
from tests.bevfg.frontends import synth

#: (name, T_01 as (x, y, theta)): body motions of the rendered pairs.
MOTIONS = {
    "left": (1.0, 0.15, np.radians(3.0)),
    "right": (2.5, -0.2, np.radians(-5.0)),
}


@pytest.fixture(scope="session")
def tex():
    return synth.texture(seed=0)


@pytest.fixture(scope="session")
def camera():
    return synth.test_camera()


@pytest.fixture(scope="session")
def pairs(tex, camera):
    """name -> (image 0, image 1, T_01) rendered with the nominal camera."""
    return {
        n: (synth.render(camera, np.eye(3), tex), synth.render(camera, se2(*m), tex), se2(*m))
        for n, m in MOTIONS.items()
    }


@pytest.fixture(scope="session")
def pitched_pair(tex, camera):
    """A pair rendered by a camera pitched 1° further down than ``camera`` says."""
    true = synth.test_camera(T_body_cam=pitched(camera.T_body_cam, np.radians(1.0)))
    T = se2(*MOTIONS["right"])
    return synth.render(true, np.eye(3), tex), synth.render(true, T, tex), T
