"""A match figure kept as ``figure_codes`` draws the same PNG as the frames' whole codes, from far less memory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bevfg.frontends import make_frontend
from bevfg.types import Camera

MODEL = Path(__file__).resolve().parents[3] / "models" / "bevdwpvo-cpu-level"

pytestmark = pytest.mark.skipif(not (MODEL / "encoder.onnx").is_file(), reason="shipped levelled model missing")


def _camera() -> Camera:
    """The camera the shipped model was exported for (the card's input camera, before its crop of the top half)."""
    c = json.loads((MODEL / "model_card.json").read_text())["camera"]
    K = np.array(c["K"])
    K[1, 2] += c["height"]
    return Camera(K, np.array(c["T_body_cam"]), c["width"], 2 * c["height"])


def _nbytes(data) -> int:
    if isinstance(data, np.ndarray):
        return data.nbytes
    if isinstance(data, tuple):
        return sum(_nbytes(d) for d in data)
    return sum(_nbytes(v) for v in vars(data).values()) if hasattr(data, "__dict__") else 0


@pytest.mark.slow
def test_figure_codes_draw_the_same_figure_as_the_codes(tmp_path):
    cam = _camera()
    # bev-dwpvo-ground's figure is its network's (NetworkFrontEnd.figure_codes, through its code parts)
    fe = make_frontend("bev-dwpvo-ground", camera=cam, model=str(MODEL), backend="onnx")
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8) for _ in range(2)]
    codes = [fe.encode(im, k, 0.1 * k, attitude=np.array([0.01, 0.0])) for k, im in enumerate(images)]
    small = fe.figure_codes(*codes)
    whole = fe.plot_matches(*codes, tmp_path / "whole.png")
    kept = fe.plot_matches(*small, tmp_path / "kept.png")
    assert whole.read_bytes() == kept.read_bytes()
    assert [c.k for c in small] == [0, 1]
    assert _nbytes(small[0].data) + _nbytes(small[1].data) < 0.02 * _nbytes(codes[0].data)  # desc alone is 4 MB
