"""BEVOdometryNet: image -> BEV keypoint maps (``encode``), map pair -> SE(2) pose (``match``).

``encode`` runs once per frame; its :class:`BEVMaps` can be cached and paired with
several other frames by ``match``, which is cheap. ``forward(img_i, img_j)`` is
``match(encode(img_i), encode(img_j))``.

Frames and the one inversion (docs/conventions.md): keypoints ``p`` of frame i and their
matches ``q`` in frame j are body-frame BEV metres. Procrustes solves ``q = R p + t``,
which is ``T_ji``; :meth:`BEVOdometryNet.match` inverts it once (marked
``# THE inversion``) to return ``T_ij = inv(T_wi) @ T_wj``, the pose of j seen from i.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from bevfg.types import Camera
from network.backbone import ImageEncoder
from network.config import NetworkConfig
from network.keypoints import block_soft_argmax, cell_centres, grid_of, sample_bilinear
from network.lift_splat import LiftSplat
from network.matcher import soft_match
from network.procrustes import pitch_aware_translation, procrustes_covariance, weighted_procrustes
from network.regress import RegressHead
from network.se2 import se2_from_xyt, se2_inverse, se2_matrix
from network.unet import UNetHead

__all__ = ["BEVMaps", "BEVOdometryNet", "PoseEstimate"]


class BEVMaps(NamedTuple):
    """BEV keypoint maps of a batch of frames (``encode``'s output).

    Attributes:
        w_pos: (B, 1, rows, cols) keypoint position logits.
        w_valid: (B, 1, rows, cols) keypoint validity in [0, 1].
        desc: (B, 248, rows, cols) dense descriptors (un-normalised).
        depth: (B, D, Hf, Wf) depth probabilities, only with ``encode(return_depth=True)``.
        attitude: (B, 2) the attitude head's body pitch and roll, radians (``attitude="learned"`` only).
    """

    w_pos: torch.Tensor
    w_valid: torch.Tensor
    desc: torch.Tensor
    depth: torch.Tensor | None = None
    attitude: torch.Tensor | None = None


class PoseEstimate(NamedTuple):
    """``match``'s output for a batch of frame pairs (i, j).

    Attributes:
        T_ij: (B, 3, 3) SE(2) pose of frame j seen from frame i (body frame, metres).
        cov: (B, 3, 3) covariance of T_ij, local tangent order (x, y, theta), m^2 / rad^2.
        ok: (B,) bool, False when the Procrustes input was degenerate.
        kpts_i: (B, N, 2) keypoints of frame i, metres.
        kpts_j: (B, N, 2) their soft matches in frame j, metres.
        weights: (B, N) Procrustes weights ``S_final = M * W_valid(p_c) * W_valid(p_m)``.
        score: (B, N) match score ``M(p_c, p_m)`` alone.
    """

    T_ij: torch.Tensor
    cov: torch.Tensor
    ok: torch.Tensor
    kpts_i: torch.Tensor
    kpts_j: torch.Tensor
    weights: torch.Tensor
    score: torch.Tensor
    prob: torch.Tensor | None = None  # (B, N, rows*cols) match distributions (training losses; not exported)
    log_var: torch.Tensor | None = None  # (B, 3) regress head only: predicted log-variances (training loss)
    depth: torch.Tensor | None = None  # (2B, D, Hf, Wf) depth probabilities, frames i then j (return_depth=True)
    attitude: torch.Tensor | None = None  # (2B, 2) predicted pitch, roll of frames i then j (attitude="learned")


class AttitudeHead(nn.Module):
    """Image features (B, F, Hf, Wf) -> body (pitch, roll) (B, 2), radians.

    Pitch moves the scene up and down the image and roll tilts it, so the features are pooled
    over columns into 4 bands but keep every row before the MLP (a global pool would lose
    where things are). The output is scaled so a unit pre-activation is 1 degree.
    """

    def __init__(self, in_channels: int, rows: int, cols: int, width: int = 24, bands: int = 4, hidden: int = 64):
        super().__init__()
        if cols % bands:
            raise ValueError(f"feature columns {cols} must split into {bands} bands")
        self.bands = bands
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, width, 3, padding=1), nn.BatchNorm2d(width), nn.ReLU(inplace=True)
        )
        self.mlp = nn.Sequential(nn.Linear(width * rows * bands, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 2))
        nn.init.zeros_(self.mlp[-1].weight)  # starts at the nominal mount
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        x = self.conv(feat)  # (B, width, Hf, Wf)
        x = x.reshape(*x.shape[:3], self.bands, -1).mean(-1)  # (B, width, Hf, bands): column bands
        return self.mlp(x.flatten(1)) * (math.pi / 180.0)


class BEVOdometryNet(nn.Module):
    """The BEV-DWPVO front end.

    Args:
        cfg: the network settings.
        camera: a camera of exactly ``cfg.image_width x cfg.image_height`` pixels; its
            voxel indices (and ground prior) are precomputed into buffers.
            :meth:`set_camera` rebuilds them for another camera.
    """

    def __init__(self, cfg: NetworkConfig, camera: Camera):
        super().__init__()
        self.cfg = cfg
        #: Whether ``match`` uses the validity maps by default (False for a UKVW-trained model).
        self.use_valid = True
        self.grid = grid_of(cfg)
        self.image_encoder = ImageEncoder(cfg)
        self.lift = LiftSplat(cfg, camera, cfg.fpn_channels)
        self.head = UNetHead(cfg.c_pv, cfg.unet_widths, cfg.norm)
        self.register_buffer("centres", cell_centres(self.grid), persistent=False)  # (rows, cols, 2) metres
        if cfg.input_highpass:
            r = torch.arange(-6, 7, dtype=torch.float32)
            g = torch.exp(-0.5 * (r / 2.0) ** 2)
            g = g / g.sum()
            self.register_buffer(
                "blur_kernel", (g[:, None] * g[None, :]).expand(3, 1, 13, 13).clone(), persistent=False
            )
        if cfg.pose_head == "regress":
            self.regressor = RegressHead(cfg.desc_dim, cfg.bev_rows, cfg.bev_cols, norm=cfg.norm)
        if cfg.tau_learnable:
            self.log_tau = nn.Parameter(torch.tensor(math.log(cfg.tau)))
        if cfg.attitude == "learned":
            self.attitude_head = AttitudeHead(cfg.fpn_channels, *cfg.feature_size)

    def temperature(self) -> torch.Tensor | float:
        """The matching softmax temperature: cfg.tau, or its trained value (tau_learnable)."""
        if not self.cfg.tau_learnable:
            return self.cfg.tau
        return self.log_tau.clamp(math.log(1e-3), math.log(0.5)).exp()

    @property
    def camera(self) -> Camera:
        return self.lift.camera

    def set_camera(self, camera: Camera) -> None:
        """Use another camera (same input size): rebuild the voxel index buffers."""
        self.lift.set_camera(camera)

    # ------------------------------------------------------------------ encode
    def encode(self, images: torch.Tensor, return_depth: bool = False, attitude: torch.Tensor | None = None) -> BEVMaps:
        """Images (B, 3, H, W) float in [0, 1] (H, W = the config's input size) -> :class:`BEVMaps`.

        ``attitude``: (B, 2) body pitch and roll, radians, relative to the ground plane: the lift
        rotates each frame's frustum into the levelled frame. Needed with ``cfg.attitude ==
        "given"``; with ``"learned"`` it overrides the head's estimate (training lifts with the
        true attitude; the head is trained beside it); with ``"none"`` it is optional (the
        nominal mount without it).
        """
        cfg = self.cfg
        if cfg.attitude == "given" and attitude is None:
            raise ValueError(f"config {cfg.name!r} lifts with a given attitude: pass encode(..., attitude=(B, 2))")
        if images.ndim != 4 or images.shape[1] != 3 or tuple(images.shape[-2:]) != (cfg.image_height, cfg.image_width):
            raise ValueError(
                f"images must be (B, 3, {cfg.image_height}, {cfg.image_width}) for config {cfg.name!r}, "
                f"got {tuple(images.shape)}"
            )
        if cfg.input_highpass:  # fixed high-pass: the layout of the scene barely moves, its texture does
            blur = torch.nn.functional.conv2d(
                torch.nn.functional.pad(images, (6, 6, 6, 6), mode="replicate"),
                self.blur_kernel.to(images.dtype),
                groups=3,
            )
            images = 4.0 * (images - blur)
        feat = self.image_encoder(images)  # (B, F, Hf, Wf)
        predicted = self.attitude_head(feat) if cfg.attitude == "learned" else None  # (B, 2)
        bev, depth = self.lift(feat, predicted if attitude is None else attitude)  # (B, C, rows, cols), (B, D, Hf, Wf)
        w_pos, w_valid, desc = self.head(bev)
        return BEVMaps(w_pos, w_valid, desc, depth if return_depth else None, predicted)

    # ------------------------------------------------------------------ match
    def match(
        self,
        maps_i: BEVMaps,
        maps_j: BEVMaps,
        *,
        R_ij_gt: torch.Tensor | None = None,
        use_valid: bool | None = None,
    ) -> PoseEstimate:
        """Relative pose of frame j seen from frame i from their BEV maps.

        Args:
            maps_i, maps_j: :class:`BEVMaps` of the same batch size B.
            R_ij_gt: optional (B, 2, 2) ground-truth rotation of T_ij (GCT, paper Sec. III-D):
                the translation is solved with this rotation; the returned rotation is
                still the predicted one (so the rotation loss trains the prediction).
            use_valid: False sets W_valid ≡ 1 (GKP, and the UKVW ablation); None: the
                model's ``use_valid`` attribute (True, or what its training used).

        With ``cfg.pose_head == "regress"`` the pose is regressed (:meth:`_regress`);
        ``R_ij_gt`` and ``use_valid`` do not apply and there are no keypoints (N = 0).
        """
        cfg, grid = self.cfg, self.grid
        if cfg.pose_head == "regress":
            return self._regress(maps_i, maps_j)
        use_valid = self.use_valid if use_valid is None else use_valid
        centres = self.centres.to(maps_i.desc.dtype)
        if cfg.desc_center:  # remove what every cell shares (static structure), keep what differs
            maps_i = maps_i._replace(desc=maps_i.desc - maps_i.desc.mean(dim=(2, 3), keepdim=True))
            maps_j = maps_j._replace(desc=maps_j.desc - maps_j.desc.mean(dim=(2, 3), keepdim=True))
        kp_i = block_soft_argmax(maps_i.w_pos, centres, cfg.block)  # (B, N, 2)
        desc_kp = sample_bilinear(maps_i.desc, kp_i, grid)  # (B, N, 248)
        m = soft_match(desc_kp, maps_j.desc, kp_i, centres, grid, self.temperature(), cfg.window_m)
        if use_valid:
            v_i = sample_bilinear(maps_i.w_valid, kp_i, grid)[..., 0]  # (B, N)
            v_j = sample_bilinear(maps_j.w_valid, m.xy, grid)[..., 0]
            w = m.score * v_i * v_j  # Eq. S_final
        else:
            w = m.score
        sol = self._solve(kp_i, m.xy, w)  # q = R p + t  ->  T_ji
        T_ij = se2_inverse(se2_matrix(sol.R, sol.t))  # THE inversion: T_ij = inv(T_ji)
        if R_ij_gt is not None:
            if R_ij_gt.shape != (kp_i.shape[0], 2, 2):
                raise ValueError(f"R_ij_gt must be (B, 2, 2), got {tuple(R_ij_gt.shape)}")
            gct = self._solve(kp_i, m.xy, w, R_fixed=R_ij_gt.transpose(1, 2))  # R_ji = R_ij^T
            T_gct = se2_inverse(se2_matrix(gct.R, gct.t))
            cov = self._covariance(kp_i, m.xy, w, T_gct, sol.ok)
            # Predicted rotation, translation from the ground-truth-rotation solve.
            T_ij = se2_matrix(T_ij[:, :2, :2], T_gct[:, :2, 2])
        else:
            cov = self._covariance(kp_i, m.xy, w, T_ij, sol.ok)
        return PoseEstimate(T_ij, cov, sol.ok, kp_i, m.xy, w, m.score, m.prob)

    def _solve(self, p, q, w, R_fixed=None):
        """Weighted Procrustes; with ``cfg.pitch_ridge`` its translation refitted beside the relative pitch."""
        sol = weighted_procrustes(p, q, w, R_fixed=R_fixed)
        if self.cfg.pitch_ridge > 0:
            height = float(self.camera.T_body_cam[2, 3])
            t, _ = pitch_aware_translation(p, q, w, sol.R, height, self.cfg.pitch_ridge)
            sol = sol._replace(t=t)
        return sol

    def _regress(self, maps_i: BEVMaps, maps_j: BEVMaps) -> PoseEstimate:
        """The "BEV + CNNs + MLPs" baseline: T_ij and a diagonal covariance straight from the maps."""
        cfg = self.cfg
        xi, log_var = self.regressor(maps_i.desc, maps_j.desc)  # (B, 3) each: T_ij directly, no inversion
        T_ij = se2_from_xyt(xi)
        floor = torch.tensor([cfg.cov_floor_xy, cfg.cov_floor_xy, cfg.cov_floor_theta], dtype=xi.dtype) ** 2
        var = cfg.cov_scale * torch.exp(log_var) + floor.to(xi.device)
        cov = var.unsqueeze(-1) * torch.eye(3, dtype=xi.dtype, device=xi.device)  # diag (diag_embed has no ONNX form)
        B = xi.shape[0]
        none2, none1 = xi.new_zeros(B, 0, 2), xi.new_zeros(B, 0)
        ok = torch.ones(B, dtype=torch.bool, device=xi.device)
        return PoseEstimate(T_ij, cov, ok, none2, none2, none1, none1, None, log_var)

    def _covariance(self, p, q, w, T_ij, ok):
        cfg = self.cfg
        return procrustes_covariance(p, q, w, T_ij, ok, cfg.cov_floor_xy, cfg.cov_floor_theta, cfg.cov_scale)

    def forward(
        self,
        img_i: torch.Tensor,
        img_j: torch.Tensor,
        return_depth: bool = False,
        attitude: torch.Tensor | None = None,
        **kw,
    ) -> PoseEstimate:
        """``match(encode(img_i), encode(img_j), **kw)`` (both frames encoded in one batch).

        ``return_depth``: also return both frames' depth probabilities (``PoseEstimate.depth``,
        frames i then j), for depth supervision. ``attitude``: (2B, 2) pitch and roll of frames
        i then j (see :meth:`encode`); the head's estimates come back in ``PoseEstimate.attitude``.
        """
        B = img_i.shape[0]
        maps = self.encode(torch.cat([img_i, img_j], dim=0), return_depth=return_depth, attitude=attitude)
        mi = BEVMaps(maps.w_pos[:B], maps.w_valid[:B], maps.desc[:B])
        mj = BEVMaps(maps.w_pos[B:], maps.w_valid[B:], maps.desc[B:])
        est = self.match(mi, mj, **kw)
        return est._replace(depth=maps.depth if return_depth else None, attitude=maps.attitude)
