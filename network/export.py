"""ONNX export of ``encode`` and ``match`` as two graphs (each frame is encoded once).

- ``encoder.onnx``: ``images (B, 3, H, W) float32 in [0, 1]`` (and, for a network lifted at a
  given attitude, ``attitude (B, 2) float32``: body pitch, roll in radians) ->
  ``w_pos (B, 1, rows, cols)``, ``w_valid (B, 1, rows, cols)``, ``desc (B, 248, rows, cols)``.
  The camera's voxel indices and ground prior are baked in as constants: export again
  after :meth:`BEVOdometryNet.set_camera`.
- ``matcher.onnx``: ``w_pos_i, w_valid_i, desc_i, w_pos_j, w_valid_j, desc_j`` ->
  ``T_ij (B, 3, 3)``, ``cov (B, 3, 3)``, ``ok (B,) bool``, ``kpts_i (B, N, 2)``,
  ``kpts_j (B, N, 2)``, ``weights (B, N)``, ``score (B, N)``.

The batch axis is dynamic. We use the TorchScript-based exporter (``dynamo=False``,
opset 17: ``grid_sample`` needs 16, the splat's ``ScatterND(reduction="add")`` needs 16);
the model avoids ops without an ONNX form (no SVD, no ``linalg.inv``, no atan2). While
exporting, a few steps take a form that ONNX Runtime runs faster (chosen by
``torch.onnx.is_in_onnx_export()``: the splat in :mod:`network.lift_splat`, the window
mask and channel norm in :mod:`network.matcher`); the torch forward is unchanged.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch
from torch import nn

from bevfg.config import to_dict
from network.model import BEVMaps, BEVOdometryNet

__all__ = ["ENCODER_FILE", "MATCHER_FILE", "OPSET", "EncoderGraph", "MatcherGraph", "export_onnx"]

ENCODER_FILE = "encoder.onnx"
MATCHER_FILE = "matcher.onnx"
OPSET = 17
ENCODER_OUTPUTS = ("w_pos", "w_valid", "desc")
MATCHER_INPUTS = ("w_pos_i", "w_valid_i", "desc_i", "w_pos_j", "w_valid_j", "desc_j")
MATCHER_OUTPUTS = ("T_ij", "cov", "ok", "kpts_i", "kpts_j", "weights", "score")


class EncoderGraph(nn.Module):
    """``net.encode`` as a plain-tensor module (for export)."""

    def __init__(self, net: BEVOdometryNet):
        super().__init__()
        self.net = net

    def forward(self, images: torch.Tensor, attitude: torch.Tensor | None = None):
        m = self.net.encode(images, attitude=attitude)
        return m.w_pos, m.w_valid, m.desc


class MatcherGraph(nn.Module):
    """``net.match`` as a plain-tensor module (for export); ``use_valid`` is fixed at export."""

    def __init__(self, net: BEVOdometryNet, use_valid: bool | None = None):
        super().__init__()
        self.net = net
        self.use_valid = use_valid

    def forward(self, w_pos_i, w_valid_i, desc_i, w_pos_j, w_valid_j, desc_j):
        est = self.net.match(
            BEVMaps(w_pos_i, w_valid_i, desc_i), BEVMaps(w_pos_j, w_valid_j, desc_j), use_valid=self.use_valid
        )
        return est.T_ij, est.cov, est.ok, est.kpts_i, est.kpts_j, est.weights, est.score


def export_onnx(model: BEVOdometryNet, out_dir: str | Path, use_valid: bool | None = None) -> tuple[Path, Path]:
    """Write ``encoder.onnx`` and ``matcher.onnx`` (plus ``network.json``: config and camera) to ``out_dir``.

    The model is exported in eval mode on CPU in float32 (a copy; ``model`` is untouched).
    ``use_valid`` is fixed in the matcher graph (None: the model's own ``use_valid``).
    Returns ``(encoder_path, matcher_path)``.
    """
    import copy

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    net = copy.deepcopy(model).to("cpu", torch.float32).eval()
    net.set_camera(net.camera)  # the cast rounded the lift's float64 geometry buffers: rebuild them
    cfg = net.cfg
    use_valid = net.use_valid if use_valid is None else bool(use_valid)
    images = torch.rand(2, 3, cfg.image_height, cfg.image_width)
    given = cfg.attitude == "given"
    attitude = torch.tensor([[0.01, -0.004], [-0.006, 0.003]]) if given else None  # (2, 2) pitch, roll
    enc_inputs = ["images", "attitude"] if given else ["images"]
    enc_path, match_path = out / ENCODER_FILE, out / MATCHER_FILE
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-derived Python ints (static here)
        maps = net.encode(images, attitude=attitude)
        torch.onnx.export(
            EncoderGraph(net),
            (images, attitude) if given else (images,),
            str(enc_path),
            input_names=enc_inputs,
            output_names=list(ENCODER_OUTPUTS),
            dynamic_axes={n: {0: "batch"} for n in (*enc_inputs, *ENCODER_OUTPUTS)},
            opset_version=OPSET,
            dynamo=False,
        )
        args = (maps.w_pos[:1], maps.w_valid[:1], maps.desc[:1], maps.w_pos[1:], maps.w_valid[1:], maps.desc[1:])
        torch.onnx.export(
            MatcherGraph(net, use_valid),
            args,
            str(match_path),
            input_names=list(MATCHER_INPUTS),
            output_names=list(MATCHER_OUTPUTS),
            dynamic_axes={n: {0: "batch"} for n in (*MATCHER_INPUTS, *MATCHER_OUTPUTS)},
            opset_version=OPSET,
            dynamo=False,
        )
    cam = net.camera
    meta = {
        "config": to_dict(cfg),
        "camera": {
            "K": cam.K.tolist(),
            "T_body_cam": cam.T_body_cam.tolist(),
            "width": cam.width,
            "height": cam.height,
        },
        "use_valid": use_valid,
        "opset": OPSET,
    }
    (out / "network.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return enc_path, match_path
