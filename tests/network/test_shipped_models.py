"""The models shipped in models/: files as their cards list them, ONNX Runtime equal to torch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from network.package import _sha256

MODELS = Path(__file__).resolve().parents[2] / "models"
SHIPPED = {"bevdwpvo-cpu": "none", "bevdwpvo-cpu-level": "given"}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_a_shipped_model_is_what_its_card_says_and_both_backends_agree(name):
    from network.checkpoint import model_from_checkpoint
    from network.onnx_runner import OnnxOdometry

    d = MODELS / name
    card = json.loads((d / "model_card.json").read_text())
    for f, meta in card["files"].items():
        assert (d / f).stat().st_size == meta["bytes"], f
        assert _sha256(d / f) == meta["sha256"], f
    net, _ = model_from_checkpoint(d / "model.pt")
    assert net.cfg.attitude == SHIPPED[name]
    ort = OnnxOdometry.from_dir(d)
    assert ort.needs_attitude == (SHIPPED[name] == "given")
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (2, 3, net.cfg.image_height, net.cfg.image_width)).astype(np.float32)
    attitudes = [None]
    if ort.needs_attitude:  # level (the points as at the nominal mount, exactly), then pitched and rolled
        attitudes = [np.zeros((2, 2), np.float32), np.array([[0.004, -0.002], [-0.003, 0.001]], np.float32)]
    for att in attitudes:
        with torch.no_grad():
            want = net.eval().encode(torch.from_numpy(x), attitude=None if att is None else torch.from_numpy(att))
        got = ort.encode(x, att)
        for name in ("desc", "w_valid", "w_pos"):
            a, b = getattr(got, name), getattr(want, name).numpy()
            off = np.abs(a - b) > 5e-4 + 1e-3 * np.abs(b)
            if att is None or not att.any():
                assert not off.any(), name
            else:
                # A levelled lift bins points placed in float64 at run time; a point within rounding of
                # a cell edge may land in either cell (torch and ONNX Runtime round differently, torch
                # not always the same way), which moves the few BEV cells around it and no others.
                # (Lifting at a wrong attitude instead: 78 % of desc off, median 9e-3.)
                assert off.mean() < 0.1, (name, off.mean())
                assert np.median(np.abs(a - b)) < 1e-4, (name, np.median(np.abs(a - b)))
