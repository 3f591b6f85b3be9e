"""Checkpoints are read with the safe unpickler: tensors and plain data load, pickled code is refused."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from bevfg import cli
from bevfg.errors import BevfgError
from network.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[2]


class _Planted:
    """Unpickling this calls ``Path.touch`` on ``marker``: proof that loading ran code."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.mark.parametrize("what", ["function", "reduce"])
def test_a_checkpoint_carrying_code_is_refused_before_it_runs(tmp_path, what):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.ckpt"
    payload = os.system if what == "function" else _Planted(marker)
    torch.save({"format": "bevfg-checkpoint-1", "x": payload}, path)
    with pytest.raises(BevfgError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert str(path) in msg and "refused" in msg, msg
    assert ("posix.system" if what == "function" else "pathlib") in msg, msg  # names what it holds
    assert not marker.exists(), "loading the checkpoint ran its code"


def test_export_refuses_a_checkpoint_carrying_code(tmp_path, capsys):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.ckpt"
    torch.save({"format": "bevfg-checkpoint-1", "x": _Planted(marker)}, path)
    assert cli.main(["export", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "refused" in err and str(path) in err and "Traceback" not in err, err
    assert not marker.exists()


@pytest.mark.parametrize("model", sorted(p.parent.name for p in (REPO / "models").glob("*/model.pt")))
def test_shipped_models_load_with_the_safe_unpickler(model):
    ckpt = load_checkpoint(REPO / "models" / model / "model.pt")
    assert isinstance(ckpt["model"], dict) and ckpt["network_config"]


def test_the_domain_check_refuses_a_checkpoint_carrying_code(tmp_path, tiny_sim_root, capsys):
    # `bevfg run --frontend auto --model CKPT` reads the checkpoint's training domain first.
    from bevfg.pipeline.domain import model_domain

    marker = tmp_path / "ran"
    path = tmp_path / "evil.ckpt"
    torch.save({"format": "bevfg-checkpoint-1", "camera": _Planted(marker)}, path)
    with pytest.raises(BevfgError, match="refused"):
        model_domain(path)
    seq = tiny_sim_root / "sequences" / "00"
    assert cli.main(["run", str(seq), "--model", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "refused" in err and "Traceback" not in err, err
    assert not marker.exists(), "loading the checkpoint ran its code"
