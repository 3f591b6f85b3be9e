"""The BEV-DWPVO network as a front end: ONNX Runtime (default) or PyTorch.

A model is a directory written by ``bevfg export`` (``model.pt``, ``encoder.onnx``,
``matcher.onnx``, ``model_card.json``) or, for the torch backend, any training
checkpoint. Images are cropped (the network's ``crop_top``) and resized to its input size,
and the intrinsics changed with them; the sequence's camera must then match the camera the ONNX graphs were
exported for (their voxel indices are baked in), otherwise the error says how to fix it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bevfg.errors import BevfgError, MissingFileError
from bevfg.frontends import FrameCode
from bevfg.geometry import nonholonomic_step
from bevfg.types import Camera, RelativePose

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


class NetworkFrontEnd:
    """Front end running a trained BEVOdometryNet.

    Args:
        camera: the camera of the images that :meth:`encode` receives (native size).
        model: model directory (``bevfg export`` output) or a training checkpoint.
        backend: "onnx" (onnxruntime, CPU) or "torch".
        device: torch device for the torch backend ("cpu" by default).
    """

    name = "bev-dwpvo"
    metric_scale = True
    has_covariance = True
    pose_head = "procrustes"  # the network config's pose_head this front end runs

    def __init__(self, camera: Camera, model: str | Path, backend: str = "onnx", device: str = "cpu"):
        import torch

        from network.dataset import input_camera, preprocess
        from network.train import model_from_checkpoint

        model = Path(model)
        if not model.exists():
            raise MissingFileError(model, "model directory or checkpoint")
        ckpt_path = model / "model.pt" if model.is_dir() else model
        if not ckpt_path.is_file():
            raise MissingFileError(ckpt_path, "model checkpoint (model.pt) of the model directory")
        self.backend = backend
        self.device = torch.device(device)
        self.net, self.ckpt = model_from_checkpoint(ckpt_path)
        cfg = self.net.cfg
        self.cfg = cfg
        if cfg.pose_head != self.pose_head:
            other = "bev-regress" if cfg.pose_head == "regress" else "bev-dwpvo"
            raise BevfgError(
                f"{model}: the model has a {cfg.pose_head!r} pose head, front end {self.name!r} runs "
                f"{self.pose_head!r} models; use --frontend {other}"
            )
        #: Whether :meth:`encode` needs each frame's body pitch and roll (a levelled model,
        #: network ``attitude: given``; the pipeline integrates them from a three-axis gyro).
        self.needs_attitude = cfg.attitude == "given"
        self.input_size = (cfg.image_width, cfg.image_height)
        self.input_camera = input_camera(camera, cfg)
        self._preprocess = preprocess  # crop + resize, as the network's training store did
        self.model_path = model
        self.card = {}
        if model.is_dir() and (model / "model_card.json").is_file():
            self.card = json.loads((model / "model_card.json").read_text())
        #: Frame stride the model was trained and evaluated for (bevfg run --stride 0 uses it).
        self.recommended_stride = int(self.card.get("recommended_stride", 1))
        #: Largest motion (m) the model was trained on; the odometry loop does not ask for longer skip edges.
        self.max_baseline_m = _trained_max_m(self.ckpt)
        #: Per-frame-gap covariance factors from the model card ({"gaps": [...], "factors": [...]}), if any.
        self.gap_factors = self.card.get("calibration", {}).get("gap_factors")
        if backend == "torch":
            self.net.set_camera(self.input_camera)
            self.net.to(self.device)
            self._onnx = None
        elif backend == "onnx":
            if not model.is_dir():
                raise BevfgError(f"{model}: the onnx backend needs a model directory from 'bevfg export'")
            from network.onnx_runner import OnnxOdometry

            trained = self.net.camera
            ok, why = _same_camera(self.input_camera, trained)
            if not ok:
                raise BevfgError(
                    f"{model}: the model was exported for another camera ({why} at the network input "
                    f"{cfg.image_width}x{cfg.image_height}); use --backend torch, or re-export the model "
                    f"for this camera with 'bevfg export CHECKPOINT --camera SEQUENCE_DIR'"
                )
            missing = [f for f in ("encoder.onnx", "matcher.onnx") if not (model / f).is_file()]
            if missing:
                raise BevfgError(
                    f"{model}: no {' / '.join(missing)} in the model directory; use --backend torch, or export "
                    f"the ONNX pair with 'bevfg export {model / 'model.pt'} --out {model}'"
                )
            self._onnx = OnnxOdometry(model / "encoder.onnx", model / "matcher.onnx")
            if self._onnx.needs_attitude != self.needs_attitude:
                raise BevfgError(
                    f"{model}: encoder.onnx {'takes' if self._onnx.needs_attitude else 'lacks'} an attitude input "
                    f"but model.pt has attitude {cfg.attitude!r}; "
                    f"re-export with 'bevfg export {ckpt_path} --out {model}'"
                )
        else:
            raise BevfgError(f"unknown backend {backend!r} (onnx or torch)")

    def describe(self) -> dict:
        return {
            "name": self.name,
            "model": str(self.model_path),
            "backend": self.backend,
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

    def match(self, code_i: FrameCode, code_j: FrameCode) -> RelativePose:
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
        if self.gap_factors:
            from network.calibrate import gap_factor

            cov = cov * gap_factor(self.gap_factors["gaps"], self.gap_factors["factors"], code_j.k - code_i.k)
        w_sum = float(np.sum(w))
        n_eff = float(w_sum**2 / max(float(np.sum(w**2)), 1e-12))
        diag = {"weight_sum": w_sum, "n_eff": n_eff}
        return RelativePose(code_i.k, code_j.k, T, cov, score=w_sum, ok=ok, diagnostics=diag)

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: Path) -> Path | None:
        """The paper's figure: keypoints of frame i and their matches on the BEV maps."""
        from bevfg.pipeline.plots import plot_bev_matches

        if self.pose_head != "procrustes":
            return None  # no keypoints to draw

        if self._onnx is not None:
            est = self._onnx.match(code_i.data, code_j.data)
            maps_i = code_i.data
            w_valid = np.asarray(maps_i.w_valid)[0, 0]
            kp_i, kp_j, w = (np.asarray(est.kpts_i)[0], np.asarray(est.kpts_j)[0], np.asarray(est.weights)[0])
        else:
            import torch

            with torch.no_grad():
                est = self.net.match(code_i.data, code_j.data)
            w_valid = code_i.data.w_valid[0, 0].cpu().numpy()
            kp_i, kp_j, w = (est.kpts_i[0].cpu().numpy(), est.kpts_j[0].cpu().numpy(), est.weights[0].cpu().numpy())
        extent = (self.cfg.x_min, self.cfg.x_max, self.cfg.y_min, self.cfg.y_max)
        return plot_bev_matches(w_valid, kp_i, kp_j, w, extent, path, title=f"frames {code_i.k} -> {code_j.k}")


class RegressFrontEnd(NetworkFrontEnd):
    """The paper's "BEV + CNNs + MLPs" baseline: the same BEV encoder, T_ij regressed by a CNN+MLP.

    Models come from ``bevfg train bevregress-cpu`` (network config ``pose_head=regress``);
    the covariance is the regressor's predicted diagonal (network/regress.py). Same options
    as :class:`NetworkFrontEnd`.
    """

    name = "bev-regress"
    pose_head = "regress"


class GroundRefinedFrontEnd(NetworkFrontEnd):
    """``bev-dwpvo-ground``: a levelled BEV-DWPVO model, each step's forward motion refined at ground resolution.

    Every frame is also warped onto its levelled ground at the same attitude
    (:class:`bevfg.frontends.ipm.LevelledIpmFrontEnd`, 0.05 m per pixel, 3-25 m ahead); ``match``
    runs the network, then tracks the ground corners from where a guess of the step puts them
    (the network's step, or ``match``'s ``prior``: the pipeline's prediction for a skip edge,
    ``takes_prior``), fits the matches that lie within ``ground_fit_x_max_m`` ahead in the later
    frame, and takes the tracker's forward translation when its step lies within ``gate_m``
    metres of the guess (:func:`bevfg.frontends.ipm.refine_forward`). The yaw moves
    ``ground_yaw_weight`` of the way to that of the tracker's fit of its matches over the whole
    reach (which resolves the heading) within the road corridor, ``ground_yaw_y_half_m`` either
    side (the raised pavements beyond the kerbs, warped as if they were road, turned its heading
    by +0.3–0.5° per step on the simulator's worlds; experiments/forward_motion/NOTES.md §25), under the
    same gate (:func:`bevfg.frontends.ipm.blend_yaw`). With ``nonholonomic`` the
    lateral translation is then the one the forward motion and the yaw imply for a vehicle
    rolling without side slip, its body origin ``rear_axle_m`` ahead of the rear axle
    (:func:`bevfg.geometry.nonholonomic_step`; the simulator's origin is the rear axle, so 0),
    else the network's. The covariance stays the network's (so the graph weighs a refined step
    as conservatively as the network's own). On the simulator's test worlds this takes the
    shipped levelled model's per-step error from 9.8 % to the figure in docs/training.md
    (experiments/forward_motion/NOTES.md §§22 and 25). Needs a levelled model
    (``attitude: given``): the attitude is what makes the ground warp usable.

    ``diagnostics``: the network's, plus ``ground_refined`` (1/0), ``ground_yaw`` (1/0: blended),
    ``ground_ok`` and ``ground_dx`` (the tracker's forward translation minus the network's, metres).
    """

    name = "bev-dwpvo-ground"
    takes_prior = True

    def __init__(
        self,
        camera: Camera,
        model: str | Path,
        backend: str = "onnx",
        device: str = "cpu",
        gate_m: float = 0.8,
        ground_fit_x_max_m: float = 10.0,
        ground_yaw_y_half_m: float = 1.5,
        ground_yaw_weight: float = 0.5,
        nonholonomic: bool = True,
        rear_axle_m: float = 0.0,
    ):
        from bevfg.frontends.ipm import LevelledIpmFrontEnd

        super().__init__(camera, model, backend, device)
        if not self.needs_attitude:
            raise BevfgError(
                f"{self.model_path}: bev-dwpvo-ground refines a levelled model's steps (network attitude: given, "
                f"e.g. models/bevdwpvo-cpu-level); this model takes images only (attitude {self.cfg.attitude!r})"
            )
        if not float(gate_m) > 0:
            raise BevfgError(f"bev-dwpvo-ground: gate_m must be > 0, got {gate_m}")
        if not float(ground_fit_x_max_m) > 3.0:
            raise BevfgError(
                f"bev-dwpvo-ground: ground_fit_x_max_m must lie beyond the ground BEV's near edge (3 m), "
                f"got {ground_fit_x_max_m}"
            )
        if not float(ground_yaw_y_half_m) > 0:
            raise BevfgError(f"bev-dwpvo-ground: ground_yaw_y_half_m must be > 0, got {ground_yaw_y_half_m}")
        if not 0.0 <= float(ground_yaw_weight) <= 1.0:
            raise BevfgError(f"bev-dwpvo-ground: ground_yaw_weight must be in [0, 1], got {ground_yaw_weight}")
        self.gate_m, self.yaw_weight = float(gate_m), float(ground_yaw_weight)
        self.nonholonomic, self.rear_axle_m = bool(nonholonomic), float(rear_axle_m)
        self.yaw_y_half_m = float(ground_yaw_y_half_m)
        self.ground = LevelledIpmFrontEnd(camera, fit_x_max=float(ground_fit_x_max_m))

    def describe(self) -> dict:
        return {**super().describe(), "name": self.name, "ground_refine_gate_m": self.gate_m,
                "ground_fit_x_max_m": self.ground.fit_x_max, "ground_yaw_y_half_m": self.yaw_y_half_m,
                "ground_yaw_weight": self.yaw_weight, "nonholonomic": self.nonholonomic,
                "rear_axle_m": self.rear_axle_m}  # fmt: skip

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        net = super().encode(image, k, t, attitude)
        return FrameCode(k, t, (net.data, self.ground.encode(image, k, t, attitude=attitude).data))

    @staticmethod
    def _part(code: FrameCode, n: int) -> FrameCode:
        return FrameCode(code.k, code.t, code.data[n])

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """The network's step refined as above. ``prior`` (3, 3), a guess of T_ij (the pipeline's
        prediction for a skip edge), seeds and gates the tracker instead of the network's step."""
        from dataclasses import replace

        from bevfg.frontends.ipm import blend_yaw, refine_forward

        rel = super().match(self._part(code_i, 0), self._part(code_j, 0))
        seed = rel.T_ij if prior is None else np.asarray(prior, dtype=np.float64)
        ground, whole = self.ground.match_fits(
            self._part(code_i, 1), self._part(code_j, 1), prior=seed, whole_y_max=self.yaw_y_half_m
        )
        T, refined, turned = rel.T_ij, False, False
        if rel.ok:
            T, refined = refine_forward(T, ground, self.gate_m, reference=seed)
            T, turned = blend_yaw(T, whole, self.yaw_weight, self.gate_m, reference=seed)
            if self.nonholonomic:
                T = nonholonomic_step(T, self.rear_axle_m)
        diag = {**rel.diagnostics, "ground_refined": float(refined), "ground_yaw": float(turned),
                "ground_ok": float(ground.ok), "ground_dx": float(ground.T_ij[0, 2] - rel.T_ij[0, 2])}  # fmt: skip
        return replace(rel, T_ij=T, diagnostics=diag)

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: Path) -> Path | None:
        return super().plot_matches(self._part(code_i, 0), self._part(code_j, 0), path)
