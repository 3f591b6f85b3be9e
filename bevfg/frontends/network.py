"""The BEV-DWPVO network as a front end: ONNX Runtime (default) or PyTorch.

A model is a directory written by ``bevfg export`` (``model.pt``, ``encoder.onnx``,
``matcher.onnx``, ``model_card.json``) or, for the torch backend, any training
checkpoint. Images are cropped (the network's ``crop_top``) and resized to its input size,
and the intrinsics changed with them. The ONNX graphs bake in the voxel indices of the camera they
were exported for: for a sequence with another camera, the onnx backend exports a pair for its
camera from the directory's model.pt on first use and caches it (:mod:`network.onnx_cache`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bevfg.errors import BevfgError, InputFileError, MissingFileError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.types import Camera, MatchFailure, RelativePose

MODEL_FILES = ("model.pt", "encoder.onnx", "matcher.onnx", "model_card.json")


def _same_camera(a: Camera, b: Camera) -> tuple[bool, str]:
    if (a.width, a.height) != (b.width, b.height):
        return False, f"size {a.width}x{a.height} vs {b.width}x{b.height}"
    dK = np.abs(np.asarray(a.K) - np.asarray(b.K)).max()
    dT = np.abs(np.asarray(a.T_body_cam) - np.asarray(b.T_body_cam)).max()
    if dK > 0.5 or dT > 1e-3:
        return False, f"intrinsics differ by up to {dK:.3g} px, T_body_cam by up to {dT:.3g}"
    return True, ""


def _trained_max_m(ckpt: dict) -> float | None:
    """The training pairs' largest distance (``data.pairs.max_m``) recorded in a checkpoint, if any."""
    try:
        return float(ckpt["train_config"]["data"]["pairs"]["max_m"])
    except (KeyError, TypeError, ValueError):
        return None


def _missing_checkpoint(model: Path, ckpt_path: Path, camera: Camera, backend: str) -> BevfgError:
    """The error for a model without model.pt; says so when its ONNX pair was exported for another camera."""
    missing = MissingFileError(ckpt_path, "model checkpoint (model.pt) of the model directory")
    meta_path = model / "network.json"
    if backend != "onnx" or not meta_path.is_file():
        return missing
    from bevfg.config import from_dict
    from network.checkpoint import camera_from_dict
    from network.config import NetworkConfig
    from network.dataset import input_camera

    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        cfg = from_dict(NetworkConfig, meta["config"], f"{meta_path}:config")
        exported = camera_from_dict(meta["camera"])
    except (ValueError, KeyError, TypeError) as e:
        return InputFileError(meta_path, f"not an ONNX export's network.json ({e})")
    ok, why = _same_camera(input_camera(camera, cfg), exported)
    if ok:
        return missing
    return BevfgError(
        f"{model}: the ONNX pair was exported for another camera ({why} at the network input "
        f"{cfg.image_width}x{cfg.image_height}) and there is no model.pt to export one for this camera from; "
        f"copy the model's model.pt into {model} (a pair for this camera is then exported and cached on first "
        f"use), or export a model directory for this camera with 'bevfg export CHECKPOINT --camera SEQUENCE_DIR "
        f"--out DIR'"
    )


def _card_checkpoint(card: dict, ckpt_path: Path, sha256: str | None = None) -> dict | None:
    """What the ONNX backend needs of ``ckpt_path`` (model.pt), read from its model card without torch.

    Returns a dict with the checkpoint's ``network_config``, ``train_config`` and ``state`` (its
    step) plus ``net_cfg`` (the NetworkConfig) and ``camera`` (the network input's Camera), or None
    when the card lacks them or its recorded sha256 of model.pt is not this file's (``sha256``,
    its :func:`network.inference.file_sha256` when the caller has it).
    """
    from bevfg.config import from_dict
    from network.config import NetworkConfig

    recorded = card.get("files", {}).get("model.pt", {}).get("sha256")
    if not recorded or "network_config" not in card or "camera" not in card:
        return None
    if sha256 is None:
        from network.inference import file_sha256

        sha256 = file_sha256(ckpt_path)
    if sha256[: len(recorded)] != recorded:
        return None
    c = card["camera"]
    camera = Camera(np.array(c["K"]), np.array(c["T_body_cam"]), int(c["width"]), int(c["height"]))
    training = card.get("training") or {}
    return {
        "network_config": card["network_config"],
        "train_config": training.get("config"),
        "state": {"step": training.get("steps")},
        "net_cfg": from_dict(NetworkConfig, card["network_config"], f"{ckpt_path.parent / 'model_card.json'}"),
        "camera": camera,
    }


class MatchFigure(NamedTuple):
    """What :meth:`NetworkFrontEnd.plot_matches` draws of a pair: frame i's w_valid (rows, cols), the
    matched keypoints kpts_i, kpts_j (N, 2) in BEV cells and their weights (N,)."""

    w_valid: np.ndarray
    kpts_i: np.ndarray
    kpts_j: np.ndarray
    weights: np.ndarray


class NetworkFrontEnd(FrontEnd):
    """Front end running a trained BEVOdometryNet.

    ``needs_attitude``, ``recommended_stride`` and ``max_baseline_m`` come from the model: a
    levelled network (``attitude: given``) lifts each frame at the body's pitch and roll; the model
    card's stride is the one it was trained and evaluated for; the training pairs' largest distance
    bounds the skip edges asked of it (a learned matcher asked for a motion beyond its training
    range and search window returns confident nonsense). A solve the network flags degenerate
    (``ok`` false) has ``failure`` DEGENERATE.

    Args:
        camera: the camera of the images that :meth:`encode` receives (native size).
        model: model directory (``bevfg export`` output) or a training checkpoint.
        backend: "onnx" (onnxruntime, CPU) or "torch".
        device: torch device for the torch backend ("cpu" by default).
    """

    name = "bev-dwpvo"
    description = "the BEV-DWPVO network: BEV keypoints, matching and weighted Procrustes (ONNX or torch)"
    metric_scale = True
    has_covariance = True
    takes_model = True
    pose_head = "procrustes"  # the network config's pose_head this front end runs

    def __init__(self, camera: Camera, model: str | Path, backend: str = "onnx", device: str = "cpu"):
        from network.inference import file_sha256, input_camera, preprocess

        model = Path(model)
        if not model.exists():
            raise MissingFileError(model, "model directory or checkpoint")
        ckpt_path = model / "model.pt" if model.is_dir() else model
        if not ckpt_path.is_file():
            raise _missing_checkpoint(model, ckpt_path, camera, backend)
        self.backend = backend
        self.card = {}
        if model.is_dir() and (model / "model_card.json").is_file():
            self.card = json.loads((model / "model_card.json").read_text())
        # The ONNX backend reads the configs from the model card when it describes this model.pt
        # (no torch import: ~190 MB of the run's memory); the torch backend rebuilds the network.
        self._ckpt_sha256 = file_sha256(ckpt_path) if backend == "onnx" else None
        light = _card_checkpoint(self.card, ckpt_path, self._ckpt_sha256) if backend == "onnx" else None
        if light is not None:
            self.net, self.ckpt, cfg, self.trained_camera = None, light, light["net_cfg"], light["camera"]
        else:
            from network.checkpoint import model_from_checkpoint

            self.net, self.ckpt = model_from_checkpoint(ckpt_path)
            cfg, self.trained_camera = self.net.cfg, self.net.camera
        self.cfg = cfg
        if cfg.pose_head != self.pose_head:
            other = "bev-regress" if cfg.pose_head == "regress" else "bev-dwpvo"
            raise BevfgError(
                f"{model}: the model has a {cfg.pose_head!r} pose head, front end {self.name!r} runs "
                f"{self.pose_head!r} models; use --frontend {other}"
            )
        self.needs_attitude = cfg.attitude == "given"
        self.input_size = (cfg.image_width, cfg.image_height)
        self.input_camera = input_camera(camera, cfg)
        self._preprocess = preprocess  # crop + resize, as the network's training store did
        self.model_path = model
        self.recommended_stride = int(self.card.get("recommended_stride", 1))
        self.max_baseline_m = _trained_max_m(self.ckpt)
        calibration = self.card.get("calibration", {})
        #: Per-frame-gap covariance factors from the model card ({"gaps": [...], "factors": [...]}), if any.
        self.gap_factors = calibration.get("gap_factors")
        #: This front end's edge-covariance shape from the model card (``calibration.edge_shape[name]``:
        #: per-gap axis scales and correlations, :func:`network.inference.edge_shape_covariance`), if any;
        #: where there is one it replaces the gap factors.
        self.edge_shape = (calibration.get("edge_shape") or {}).get(self.name)
        if self.edge_shape is not None:
            from network.inference import check_edge_shape

            try:
                check_edge_shape(self.edge_shape)
            except ValueError as e:
                raise InputFileError(model / "model_card.json", f"calibration.edge_shape[{self.name!r}]: {e}") from None
        if backend == "torch":
            import torch

            self.device = torch.device(device)
            self.net.set_camera(self.input_camera)
            self.net.to(self.device)
            self._onnx = None
            self.onnx_dir = None
        elif backend == "onnx":
            self._onnx = self._open_onnx(model, ckpt_path)
        else:
            raise BevfgError(f"unknown backend {backend!r} (onnx or torch)")

    def _open_onnx(self, model: Path, ckpt_path: Path):
        """The ONNX pair for this camera: the model directory's own, or one exported and cached for it."""
        cfg = self.cfg
        if not model.is_dir():
            raise BevfgError(f"{model}: the onnx backend needs a model directory from 'bevfg export'")
        from network.onnx_runner import OnnxOdometry

        ok, _ = _same_camera(self.input_camera, self.trained_camera)
        if ok:
            missing = [f for f in ("encoder.onnx", "matcher.onnx") if not (model / f).is_file()]
            if missing:
                raise BevfgError(
                    f"{model}: no {' / '.join(missing)} in the model directory; use --backend torch, or export "
                    f"the ONNX pair with 'bevfg export {model / 'model.pt'} --out {model} --force'"
                )
            self.onnx_dir = model
        else:  # graphs baked for another camera: a pair for this one, from the cache (exported on first use)
            from network.onnx_cache import cached_onnx_pair

            net = self.net
            if net is None:  # configs came from the model card: the export needs the network itself
                from network.checkpoint import model_from_checkpoint

                net, _ = model_from_checkpoint(ckpt_path)
            self.onnx_dir = cached_onnx_pair(net, self.input_camera, self._ckpt_sha256).directory
        onnx = OnnxOdometry.from_dir(self.onnx_dir)
        if onnx.needs_attitude != self.needs_attitude:
            raise BevfgError(
                f"{self.onnx_dir}: encoder.onnx {'takes' if onnx.needs_attitude else 'lacks'} an attitude input "
                f"but model.pt has attitude {cfg.attitude!r}; "
                f"re-export with 'bevfg export {ckpt_path} --out {model} --force'"
            )
        return onnx

    def describe(self) -> dict:
        return {
            "name": self.name,
            "model": str(self.model_path),
            "backend": self.backend,
            "onnx_dir": None if self.onnx_dir is None else str(self.onnx_dir),
            "network": self.cfg.name,
            "input": f"{self.input_size[0]}x{self.input_size[1]}",
            "trained_steps": self.ckpt.get("state", {}).get("step"),
            "max_baseline_m": self.max_baseline_m,
            "attitude": self.cfg.attitude,
        }

    def _prepare(self, image: np.ndarray) -> np.ndarray:
        if image.ndim != 3 or image.shape[2] != 3:
            raise BevfgError(f"expected an (H, W, 3) RGB image, got shape {image.shape}")
        image = self._preprocess(image, self.input_size, self.cfg.crop_top)
        return (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]  # (1, 3, H, W)

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        """Encode one (H, W, 3) RGB image; ``attitude`` (pitch, roll) radians for a levelled model."""
        x = self._prepare(image)
        att = None
        if self.needs_attitude:
            if attitude is None:
                raise BevfgError(
                    f"{self.model_path}: the model lifts each frame at the body's pitch and roll (attitude: given); "
                    "encode needs attitude=(pitch, roll)"
                )
            att = np.asarray(attitude, dtype=np.float32).reshape(1, 2)
        elif attitude is not None:
            raise BevfgError(f"{self.model_path}: the model takes images only (attitude {self.cfg.attitude!r})")
        if self._onnx is not None:
            return FrameCode(k, t, self._onnx.encode(x, att))
        import torch

        with torch.no_grad():
            a = None if att is None else torch.from_numpy(att).to(self.device)
            maps = self.net.encode(torch.from_numpy(x).to(self.device), attitude=a)
        return FrameCode(k, t, maps)

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """T_ij from the network's BEV keypoint matches (``prior`` is not used: ``takes_prior`` is false)."""
        if self._onnx is not None:
            est = self._onnx.match(code_i.data, code_j.data)
            T, cov, ok = np.asarray(est.T_ij)[0], np.asarray(est.cov)[0], bool(np.asarray(est.ok)[0])
            w = np.asarray(est.weights)[0]
        else:
            import torch

            with torch.no_grad():
                est = self.net.match(code_i.data, code_j.data)
            T = est.T_ij[0].double().cpu().numpy()
            cov = est.cov[0].double().cpu().numpy()
            ok = bool(est.ok[0])
            w = est.weights[0].double().cpu().numpy()
        T = np.asarray(T, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        cov = self._calibrated(cov, code_j.k - code_i.k, ok)
        w_sum = float(np.sum(w))
        n_eff = float(w_sum**2 / max(float(np.sum(w**2)), 1e-12))
        diag = {"weight_sum": w_sum, "n_eff": n_eff}
        failure = None if ok else MatchFailure.DEGENERATE
        return RelativePose(code_i.k, code_j.k, T, cov, score=w_sum, ok=ok, diagnostics=diag, failure=failure)

    def _calibrated(self, cov: np.ndarray, gap: int, ok: bool) -> np.ndarray:
        """The model card's calibration of a pair's covariance (3, 3), ``gap`` frames apart: the edge shape
        of this front end (ok pairs; a degenerate one keeps its stated covariance), else the gap factor."""
        from network.inference import edge_shape_covariance, gap_factor

        if self.edge_shape:
            return edge_shape_covariance(cov, gap, self.edge_shape) if ok else cov
        if self.gap_factors:
            return cov * gap_factor(self.gap_factors["gaps"], self.gap_factors["factors"], gap)
        return cov

    def release_memory(self) -> None:
        """ONNX Runtime's free arena memory (the encoder's activations) back to the system."""
        if self._onnx is not None:
            self._onnx.release_memory()

    def figure_codes(self, code_i: FrameCode, code_j: FrameCode) -> tuple[FrameCode, FrameCode]:
        """The pair matched now, its codes reduced to the :class:`MatchFigure` that :meth:`plot_matches` draws.

        The maps of a pair are ~4 MB a frame (desc); the figure is frame i's w_valid and N keypoints.
        """
        fig = self._match_figure(code_i, code_j) if self.pose_head == "procrustes" else None
        return FrameCode(code_i.k, code_i.t, fig), FrameCode(code_j.k, code_j.t, None)

    def _match_figure(self, code_i: FrameCode, code_j: FrameCode) -> MatchFigure:
        """Frame i's w_valid and the matcher's keypoints and weights of the pair (numpy)."""
        if self._onnx is not None:
            est = self._onnx.match(code_i.data, code_j.data)
            w_valid = np.asarray(code_i.data.w_valid)[0, 0]
            kp_i, kp_j, w = (np.asarray(est.kpts_i)[0], np.asarray(est.kpts_j)[0], np.asarray(est.weights)[0])
        else:
            import torch

            with torch.no_grad():
                est = self.net.match(code_i.data, code_j.data)
            w_valid = code_i.data.w_valid[0, 0].cpu().numpy()
            kp_i, kp_j, w = (est.kpts_i[0].cpu().numpy(), est.kpts_j[0].cpu().numpy(), est.weights[0].cpu().numpy())
        return MatchFigure(np.array(w_valid), np.array(kp_i), np.array(kp_j), np.array(w))

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: Path) -> Path | None:
        """The paper's figure: keypoints of frame i and their matches on the BEV maps.

        ``code_i``, ``code_j``: the frames' codes, or what :meth:`figure_codes` made of them.
        """
        from bevfg.pipeline.plots import plot_bev_matches

        if self.pose_head != "procrustes":
            return None  # no keypoints to draw
        fig = code_i.data if isinstance(code_i.data, MatchFigure) else self._match_figure(code_i, code_j)
        extent = (self.cfg.x_min, self.cfg.x_max, self.cfg.y_min, self.cfg.y_max)
        return plot_bev_matches(
            fig.w_valid, fig.kpts_i, fig.kpts_j, fig.weights, extent, path, title=f"frames {code_i.k} -> {code_j.k}"
        )


class RegressFrontEnd(NetworkFrontEnd):
    """The paper's "BEV + CNNs + MLPs" baseline: the same BEV encoder, T_ij regressed by a CNN+MLP.

    Models come from ``bevfg train bevregress-cpu`` (network config ``pose_head=regress``);
    the covariance is the regressor's predicted diagonal (network/regress.py). Same options
    as :class:`NetworkFrontEnd`.
    """

    name = "bev-regress"
    description = "the paper's BEV + CNNs + MLPs baseline: the BEV encoder, T_ij regressed"
    pose_head = "regress"
