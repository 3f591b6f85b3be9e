"""The network front end on a camera its ONNX pair was not exported for (the KITTI 06 camera)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bevfg.data import open_sequence
from bevfg.errors import BevfgError, MissingFileError
from bevfg.frontends import make_frontend
from network import onnx_cache
from tests.conftest import REPO

MODELS = REPO / "models"


def _theta(T) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bevdwpvo-cpu", "bevdwpvo-cpu-level"])
def test_a_shipped_model_on_the_kitti_camera_agrees_with_torch(name, kitti06_snippet, monkeypatch):
    """The pair exported for the KITTI camera on first use gives torch's T_ij to 1e-4 m / 1e-5 rad."""
    seq = open_sequence(kitti06_snippet)
    model = MODELS / name
    fe_o = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    assert fe_o.onnx_dir.parent == onnx_cache.cache_root() / "onnx"  # not the shipped (simulator) pair
    fe_t = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    att = {0: (0.0, 0.0), 3: (0.004, -0.002), 6: (-0.003, 0.001)}  # (pitch, roll) for the levelled model
    codes = {}
    for k in att:
        a = att[k] if fe_o.needs_attitude else None
        codes[k] = [fe.encode(seq.image(k), k, seq.stamps[k], attitude=a) for fe in (fe_o, fe_t)]
    for i, j in ((0, 3), (3, 6), (0, 6)):
        ro, rt = fe_o.match(codes[i][0], codes[j][0]), fe_t.match(codes[i][1], codes[j][1])
        assert np.abs(ro.T_ij[:2, 2] - rt.T_ij[:2, 2]).max() < 1e-4, (i, j, ro.T_ij, rt.T_ij)
        assert abs(_theta(ro.T_ij) - _theta(rt.T_ij)) < 1e-5, (i, j)
        assert ro.ok == rt.ok and np.linalg.norm(rt.T_ij[:2, 2]) > 0.1  # a real motion, not two zeros

    def no_export(*args, **kwargs):
        raise AssertionError("exported again")

    monkeypatch.setattr(onnx_cache, "export_onnx", no_export)
    again = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")  # the cached pair
    assert again.onnx_dir == fe_o.onnx_dir


def test_the_camera_of_the_export_uses_the_shipped_pair():
    import json

    from network.checkpoint import camera_from_dict

    d = MODELS / "bevdwpvo-cpu"
    cam = camera_from_dict(json.loads((d / "network.json").read_text())["camera"])  # at the input size, no crop
    assert make_frontend("bev-dwpvo", camera=cam, model=d, backend="onnx").onnx_dir == d


def _without_checkpoint(tmp_path):
    d = tmp_path / "onnx-only"
    d.mkdir()
    for f in ("encoder.onnx", "matcher.onnx", "network.json", "model_card.json"):
        os.symlink(MODELS / "bevdwpvo-cpu" / f, d / f)
    return d


def test_a_model_without_model_pt_on_another_camera_says_what_to_do(kitti06_snippet, tmp_path):
    d = _without_checkpoint(tmp_path)
    seq = open_sequence(kitti06_snippet)
    with pytest.raises(BevfgError, match=r"exported for another camera .* no model\.pt .*bevfg export") as e:
        make_frontend("bev-dwpvo", camera=seq.camera, model=d, backend="onnx")
    assert str(d) in str(e.value)
    with pytest.raises(MissingFileError, match=r"model\.pt"):  # the torch backend needs the weights in any case
        make_frontend("bev-dwpvo", camera=seq.camera, model=d, backend="torch")
