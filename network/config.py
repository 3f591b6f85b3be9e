"""Settings of the BEV-DWPVO network (``NetworkConfig``) and nominal camera mountings.

One YAML file per named configuration lives in ``configs/network/`` (``cpu.yaml``,
``paper.yaml``, the ablations, …). A bare name such as ``"cpu"`` resolves to that file;
a path is read as given. Loading is strict (unknown keys fail) and accepts
``key=value`` overrides, through :func:`bevfg.config.load_config`.

Nominal cameras (``configs/network/cameras/{kitti,nclt,oxford,sim}.yaml``) describe each
dataset's camera so a network can be built, tested, exported and benchmarked without the
dataset; a dataset reader's own calibration always takes precedence at run time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from bevfg.config import load_config
from bevfg.errors import ConfigError, MissingFileError
from bevfg.geometry import R_BODY_CAM
from bevfg.types import Camera

__all__ = [
    "CONFIG_DIR",
    "CameraConfig",
    "NetworkConfig",
    "camera_from_config",
    "load_camera",
    "load_network_config",
    "network_config_names",
]

#: Directory of the named network configs (``<repo>/configs/network``).
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "network"


@dataclass(frozen=True)
class NetworkConfig:
    """Every setting of :class:`network.model.BEVOdometryNet` (units in the comments).

    BEV grid convention (one convention everywhere, docs/network.md, "Conventions"): the map has
    ``bev_rows x bev_cols`` cells; row r spans body x in ``[x_min + r*cell, x_min + (r+1)*cell)``,
    column c spans body y in ``[y_min + c*cell, …)``; a cell's coordinate is its centre
    ``(x_min + (r + 0.5) * cell, y_min + (c + 0.5) * cell)`` in metres.
    """

    name: str = "default"  # free text, stored with checkpoints / model cards

    # --- image backbone -------------------------------------------------------------
    backbone: Literal["small", "resnet50"] = "small"  # "small": ResNet-style net written here
    backbone_widths: tuple[int, ...] = (16, 24, 48, 64)  # small: channels of stem (/2) and stages (/4, /8, /16)
    backbone_blocks: tuple[int, ...] = (1, 1, 1)  # small: residual blocks per stage (/4, /8, /16)
    fpn_channels: int = 48  # channels of the FPN output that feeds the depth/context head
    norm: Literal["batch", "group"] = "batch"  # normalisation layers of backbone and UNet
    image_width: int = 320  # network input width, pixels (images are resized to this)
    image_height: int = 96  # network input height, pixels
    crop_top: float = 0.0  # fraction of the source image's rows cut from the top before the resize
    lift_stride: int = 4  # image pixels per frustum cell (2, 4, 8, 16); FPN upsamples to it

    # --- depth bins and context (lift) ---------------------------------------------
    depth_min: float = 2.0  # first depth bin centre, metres (camera z)
    depth_max: float = 28.0  # last depth bin centre, metres
    depth_bins: int = 131  # number of depth bins D (inclusive of both ends)
    depth_spacing: Literal["linear", "inverse"] = "linear"  # bins equally spaced in depth or in 1/depth
    c_pv: int = 32  # context channels per frustum cell (C_PV = C_BEV)
    z_min: float = -5.0  # lowest body z kept in the single BEV height bin, metres
    z_max: float = 3.0  # highest body z kept, metres
    # "count": divide each cell's sum by its frustum-point count; "mass": divide by the depth-probability
    # mass that landed in the cell, then subtract each channel's mean over the visible cells and zero the
    # invisible ones, so the BEV holds what was seen there rather than the static shape of the camera's
    # field of view (which otherwise dominates matching: every match snaps to zero motion).
    bev_norm: Literal["none", "count", "mass"] = "none"
    bev_mass_min: float = 0.05  # "mass": cells with less depth-probability mass than this are invisible
    input_highpass: bool = False  # feed the backbone image - gaussian_blur(image) (sigma 2 px): texture, not layout
    desc_center: bool = False  # subtract each descriptor channel's mean over the map before cosine matching

    # --- ground-plane depth prior (lever; "none" is paper-faithful) -----------------
    depth_prior: Literal["none", "ground"] = "none"  # add a flat-ground Gaussian log-prior to the depth logits
    depth_prior_sigma_rel: float = 0.05  # prior std as a fraction of the ground depth (>= one bin), 1
    depth_prior_strength: float = 1.0  # initial multiplier of the log-prior, 1
    depth_prior_learnable: bool = True  # whether that multiplier is a trained parameter
    depth_prior_floor: float = -8.0  # the log-prior is clamped below at this value (nats) so objects can win

    # --- per-frame attitude (lever; "none" is paper-faithful) -------------------------
    # The lift assumes the camera sits on the vehicle at its nominal mount. Body pitch and roll
    # (vibration, braking) move every ground point's BEV position: 0.37 deg of pitch change between
    # two frames shifts ground at 10 m by ~0.3 m. "given": encode() takes each frame's body pitch and
    # roll relative to the ground plane, (B, 2) radians (from an INS, or the simulator's ground truth),
    # and lifts into the levelled frame; "learned": a small head regresses them from the image
    # features (trained against ground truth, optim.attitude_weight) and the lift uses its estimate.
    attitude: Literal["none", "given", "learned"] = "none"

    # --- BEV grid ----------------------------------------------------------------------
    x_min: float = 0.0  # body x of the grid's near edge, metres
    x_max: float = 25.6  # body x of the far edge, metres (exclusive)
    y_min: float = -12.8  # body y of the right edge, metres
    y_max: float = 12.8  # body y of the left edge, metres (exclusive)
    cell: float = 0.4  # BEV cell size, metres

    # --- UNet keypoint head ---------------------------------------------------------------
    unet_widths: tuple[int, ...] = (8, 16, 32, 64, 128)  # encoder widths, one per level (4 downsamplings)
    desc_dim: int = 248  # descriptor channels = sum(unet_widths)

    # --- keypoints and matching ------------------------------------------------------------
    block: int = 8  # keypoint block size, cells (one keypoint per block x block cells)
    tau: float = 0.01  # softmax temperature of the cosine-similarity matching, 1
    tau_learnable: bool = False  # train log(tau) (init: tau), clamped to [1e-3, 0.5]; lets matches go sub-cell
    window_m: float = 6.4  # half-width of the square search window around a keypoint, metres
    # "procrustes": keypoints + soft matching + weighted Procrustes (BEV-DWPVO); "regress": the paper's
    # "BEV + CNNs + MLPs" baseline, a CNN+MLP on the two descriptor maps regresses T_ij (network/regress.py)
    pose_head: Literal["procrustes", "regress"] = "procrustes"
    # > 0: the translation solve fits the step's relative pitch beside it (ridge weight on it, m² per
    # rad², network.procrustes.pitch_aware_translation); 0: plain Procrustes
    pitch_ridge: float = 0.0

    # --- covariance ---------------------------------------------------------------------------
    cov_floor_xy: float = 0.02  # std floor added to x and y, metres
    cov_floor_theta: float = 0.002  # std floor added to theta, radians
    cov_scale: float = 1.0  # calibration factor on the covariance (fit on validation data), 1

    def __post_init__(self):
        def bad(msg: str):
            raise ValueError(msg)

        if self.image_width <= 0 or self.image_height <= 0:
            bad(f"image size must be positive, got {self.image_width}x{self.image_height}")
        if self.pitch_ridge < 0:
            bad(f"pitch_ridge must be >= 0 (0: off), got {self.pitch_ridge}")
        if not 0.0 <= self.crop_top < 0.9:
            bad(f"crop_top must be a fraction in [0, 0.9), got {self.crop_top}")
        if self.lift_stride not in (2, 4, 8, 16):
            bad(f"lift_stride must be 2, 4, 8 or 16, got {self.lift_stride}")
        top = 32 if self.backbone == "resnet50" else 16
        if self.image_width % top or self.image_height % top:
            bad(f"image size {self.image_width}x{self.image_height} must be a multiple of {top} for {self.backbone}")
        if self.backbone == "small" and (len(self.backbone_widths) != 4 or len(self.backbone_blocks) != 3):
            bad("small backbone needs 4 backbone_widths (stem, /4, /8, /16) and 3 backbone_blocks")
        if not (0 < self.depth_min < self.depth_max) or self.depth_bins < 2:
            bad(f"depth bins need 0 < depth_min < depth_max and >= 2 bins, got {self.depth_min}, {self.depth_max}")
        if self.z_min >= self.z_max:
            bad(f"z_min {self.z_min} must be below z_max {self.z_max}")
        if self.cell <= 0:
            bad(f"cell must be positive, got {self.cell}")
        for lo, hi, axis in ((self.x_min, self.x_max, "x"), (self.y_min, self.y_max, "y")):
            n = (hi - lo) / self.cell
            if abs(n - round(n)) > 1e-6 or n < 1:
                bad(f"{axis} range [{lo}, {hi}) is not a whole number of {self.cell} m cells")
        if len(self.unet_widths) != 5:
            bad(f"unet_widths needs 5 levels, got {self.unet_widths}")
        if self.desc_dim != sum(self.unet_widths):
            bad(f"desc_dim {self.desc_dim} must equal sum(unet_widths) = {sum(self.unet_widths)}")
        for n, axis in ((self.bev_rows, "rows"), (self.bev_cols, "cols")):
            if n % 16:
                bad(f"BEV {axis} {n} must be a multiple of 16 (4 UNet downsamplings)")
            if n % self.block:
                bad(f"BEV {axis} {n} must be a multiple of the keypoint block {self.block}")
        if self.tau <= 0 or self.window_m < self.cell:
            bad(f"tau must be > 0 and window_m >= one cell, got tau={self.tau}, window_m={self.window_m}")
        if self.depth_prior_sigma_rel <= 0:
            bad("depth_prior_sigma_rel must be positive")

    # derived quantities -----------------------------------------------------------------
    @property
    def bev_rows(self) -> int:
        """Cells along body x."""
        return round((self.x_max - self.x_min) / self.cell)

    @property
    def bev_cols(self) -> int:
        """Cells along body y."""
        return round((self.y_max - self.y_min) / self.cell)

    @property
    def num_keypoints(self) -> int:
        """Keypoints per frame: one per block."""
        return (self.bev_rows // self.block) * (self.bev_cols // self.block)

    @property
    def feature_size(self) -> tuple[int, int]:
        """(Hf, Wf) of the frustum feature map."""
        return self.image_height // self.lift_stride, self.image_width // self.lift_stride

    def depth_values(self) -> np.ndarray:
        """(D,) depth bin centres in metres, increasing."""
        if self.depth_spacing == "linear":
            return np.linspace(self.depth_min, self.depth_max, self.depth_bins)
        inv = np.linspace(1.0 / self.depth_min, 1.0 / self.depth_max, self.depth_bins)
        return 1.0 / inv


def network_config_names() -> list[str]:
    """Names of the configs in ``configs/network/`` (file stems)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def _resolve(path_or_name: str | Path, directory: Path, what: str) -> Path:
    p = Path(path_or_name)
    if p.suffix in (".yaml", ".yml") or p.is_file() or len(p.parts) > 1:
        return p
    candidate = directory / f"{p}.yaml"
    if not candidate.is_file():
        names = sorted(q.stem for q in directory.glob("*.yaml"))
        raise MissingFileError(candidate, f"{what} {str(path_or_name)!r} (known: {', '.join(names)})")
    return candidate


def load_network_config(path_or_name: str | Path, overrides=()) -> NetworkConfig:
    """Load a NetworkConfig from a YAML path or a bare name (``"cpu"`` -> configs/network/cpu.yaml).

    Args:
        path_or_name: a YAML path, or the stem of a file in ``configs/network/``.
        overrides: ``key=value`` strings applied on top of the file.
    Raises:
        MissingFileError: unknown name or missing file; ConfigError: bad key or value.
    """
    return load_config(NetworkConfig, _resolve(path_or_name, CONFIG_DIR, "network config"), overrides)


# --------------------------------------------------------------------------- cameras


@dataclass(frozen=True)
class CameraConfig:
    """A nominal pinhole camera mounted on the vehicle (one per dataset).

    The mounting is built as: camera axes (x right, y down, z forward) turned into the
    body axes, then pitched down by ``pitch_deg`` about body y, yawed by ``yaw_deg``
    about body z (180 for a rear-facing camera), and placed at ``(x_m, y_m, height_m)``.
    """

    name: str = "camera"
    width: int = 640  # image width, pixels
    height: int = 192  # image height, pixels
    fx: float = 349.2  # focal length, pixels
    fy: float = 349.2  # focal length, pixels
    cx: float = 319.5  # principal point, pixels (pixel centres at integers)
    cy: float = 95.5  # principal point, pixels
    height_m: float = 1.65  # camera height above the ground plane (body origin), metres
    pitch_deg: float = 0.0  # downward pitch, degrees (positive looks at the ground)
    yaw_deg: float = 0.0  # yaw of the optical axis from body x, degrees (180 = rear camera)
    x_m: float = 0.0  # camera position along body x, metres
    y_m: float = 0.0  # camera position along body y, metres
    source: str = ""  # where the numbers come from


def camera_from_config(cc: CameraConfig) -> Camera:
    """The :class:`bevfg.types.Camera` of a nominal camera config."""
    K = np.array([[cc.fx, 0.0, cc.cx], [0.0, cc.fy, cc.cy], [0.0, 0.0, 1.0]])
    p, y = math.radians(cc.pitch_deg), math.radians(cc.yaw_deg)
    R_pitch = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
    R_yaw = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = R_yaw @ R_pitch @ R_BODY_CAM
    T[:3, 3] = (cc.x_m, cc.y_m, cc.height_m)
    return Camera(K=K, T_body_cam=T, width=cc.width, height=cc.height)


def load_camera(path_or_name: str | Path, cfg: NetworkConfig | None = None, overrides=()) -> Camera:
    """A nominal camera by name (``configs/network/cameras/NAME.yaml``) or YAML path.

    With ``cfg`` the camera is that of the network's input images (cropped by ``crop_top``, resized).
    """
    cc = load_config(CameraConfig, _resolve(path_or_name, CONFIG_DIR / "cameras", "camera config"), overrides)
    cam = camera_from_config(cc)
    if cfg is not None:
        from network.dataset import input_camera

        cam = input_camera(cam, cfg)
    return cam


def check_camera(cfg: NetworkConfig, camera: Camera) -> None:
    """Raise ConfigError when ``camera`` does not describe images of the config's input size."""
    if (camera.width, camera.height) != (cfg.image_width, cfg.image_height):
        raise ConfigError(
            f"camera is {camera.width}x{camera.height} but network config {cfg.name!r} expects "
            f"{cfg.image_width}x{cfg.image_height}; use network.dataset.input_camera(camera, cfg)"
        )
