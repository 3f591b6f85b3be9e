"""The ONNX path of the network front end reads its model card, not model.pt: torch is never imported."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bevfg.frontends.network import _card_checkpoint

REPO = Path(__file__).resolve().parents[3]
MODEL = REPO / "models" / "bevdwpvo-cpu-level"

pytestmark = pytest.mark.skipif(not (MODEL / "model_card.json").is_file(), reason="shipped model missing")

# Build the front end for the camera the model was exported for (the card's input camera, before
# its crop of the top half), encode two frames, match them; report whether torch got imported.
_SCRIPT = """
import json, sys
import numpy as np
from bevfg.frontends import make_frontend
from bevfg.types import Camera
card = json.load(open(sys.argv[1] + "/model_card.json"))
c = card["camera"]
K = np.array(c["K"]); K[1, 2] += c["height"]  # the source image: twice the rows, the top half cropped
cam = Camera(K, np.array(c["T_body_cam"]), c["width"], 2 * c["height"])
fe = make_frontend(sys.argv[2], camera=cam, model=sys.argv[1], backend="onnx")
rng = np.random.default_rng(0)
img = [rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8) for _ in range(2)]
codes = [fe.encode(im, k, 0.1 * k, attitude=np.zeros(2)) for k, im in enumerate(img)]
rel = fe.match(*codes)
print(json.dumps({"torch": "torch" in sys.modules, "T": rel.T_ij.tolist(), "steps": fe.describe()["trained_steps"]}))
"""


def _run(model: Path, frontend: str = "bev-dwpvo") -> dict:
    r = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(model), frontend], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_onnx_run_path_does_not_import_torch():
    for frontend in ("bev-dwpvo", "bev-dwpvo-ground"):
        got = _run(MODEL, frontend)
        assert got["torch"] is False, frontend
        assert np.isfinite(got["T"]).all()
        assert got["steps"] == json.loads((MODEL / "model_card.json").read_text())["training"]["steps"]


def test_card_gives_what_model_pt_gives():
    from network.checkpoint import model_from_checkpoint

    card = json.loads((MODEL / "model_card.json").read_text())
    light = _card_checkpoint(card, MODEL / "model.pt")
    net, ckpt = model_from_checkpoint(MODEL / "model.pt")
    assert light["net_cfg"] == net.cfg
    np.testing.assert_array_equal(light["camera"].K, net.camera.K)
    np.testing.assert_array_equal(light["camera"].T_body_cam, net.camera.T_body_cam)
    assert (light["camera"].width, light["camera"].height) == (net.camera.width, net.camera.height)
    assert light["train_config"] == ckpt["train_config"] and light["state"]["step"] == ckpt["state"]["step"]


def test_a_card_that_does_not_describe_model_pt_is_not_used(tmp_path):
    model = tmp_path / "m"
    shutil.copytree(MODEL, model)
    card = json.loads((model / "model_card.json").read_text())
    assert _card_checkpoint(card, model / "model.pt") is not None
    with open(model / "model.pt", "ab") as f:  # another model.pt than the card's
        f.write(b"\0")
    assert _card_checkpoint(card, model / "model.pt") is None
    del card["files"]
    assert _card_checkpoint(card, MODEL / "model.pt") is None
