"""PV -> BEV lifting (Lift-Splat-Shoot style, paper Sec. III-A) with precomputed voxel indices.

Stages, named after the paper's: :func:`network.frustum.create_frustum` (pixel centres x
depth bins), :func:`network.frustum.get_geometry` (their body-frame 3-D points),
:func:`network.frustum.voxel_indices` (which BEV cell each frustum point falls in), then, here,
:func:`voxel_pooling` (the fast ``scatter_add`` path used in ``forward``; a row-wise
``ScatterND`` form of it while exporting to ONNX, faster under ONNX Runtime) beside
:func:`voxel_pooling_reference` (a slow loop over frustum points, for tests), and the
:class:`LiftSplat` module that runs them.

Everything that depends only on the calibration and the grid is computed once, in
numpy, and stored as buffers; ``forward`` has no data-dependent masking, sorting or
custom op, so the graph exports to ONNX.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from bevfg.types import Camera
from network.config import NetworkConfig
from network.frustum import (
    attitude_rotation,
    body_rays,
    cell_index,
    create_frustum,
    get_geometry,
    ground_depth,
    ground_log_prior,
    ground_log_prior_torch,
    voxel_indices,
)

__all__ = [
    "ATTITUDE_MARGIN_M",
    "ATTITUDE_MAX_RAD",
    "LiftSplat",
    "levelled_pooling",
    "voxel_pooling",
    "voxel_pooling_reference",
]


#: Largest body pitch or roll (radians) the levelled lift takes; larger attitudes are clamped to it.
ATTITUDE_MAX_RAD = float(np.radians(3.0))
#: Frustum points within this distance (metres) of the grid's box at the nominal mount are the
#: levelled lift's candidates: a 3 deg rotation moves a point at the last depth bin by less.
ATTITUDE_MARGIN_M = 1.6


def voxel_pooling(
    depth: torch.Tensor,
    context: torch.Tensor | None,
    point: torch.Tensor,
    pixel: torch.Tensor,
    cell: torch.Tensor,
    n_cells: int,
) -> torch.Tensor:
    """Fast sum pooling of the frustum features ``depth ⊗ context`` into BEV cells.

    Only the frustum points inside the grid are formed (never the full (C, D, Hf, Wf) tensor).

    Args:
        depth: (B, D, Hf, Wf) depth probabilities.
        context: (B, C, Hf, Wf) context features; None pools the depth alone (C = 1: the
            probability mass per cell, as with a context of ones).
        point, pixel, cell: (P,) int64 indices from :func:`voxel_indices`.
        n_cells: bev_rows * bev_cols.
    Returns:
        (B, C, n_cells) summed features.
    """
    if torch.onnx.is_in_onnx_export():
        return _voxel_pooling_rows(depth, context, point, pixel, cell, n_cells)
    if context is None:
        context = torch.ones_like(depth[:, :1])
    B, C = context.shape[:2]
    d_pts = depth.reshape(B, -1).index_select(1, point)  # (B, P)
    c_pts = context.reshape(B, C, -1).index_select(2, pixel)  # (B, C, P)
    vals = c_pts * d_pts.unsqueeze(1)  # (B, C, P)
    out = torch.zeros(B, C, n_cells, dtype=vals.dtype, device=vals.device)
    return out.scatter_add(2, cell.view(1, 1, -1).expand(B, C, -1), vals)


class _ScatterAddRows(torch.autograd.Function):
    """``out[index[p, 0]] += src[p]`` over the leading axis; exports as ``ScatterND(reduction="add")``.

    (torch exports ``index_put_(accumulate=True)`` as a ScatterND *without* reduction,
    wrong for repeated indices, so the node is written here.)
    """

    @staticmethod
    def forward(ctx, out: torch.Tensor, index: torch.Tensor, src: torch.Tensor) -> torch.Tensor:
        return out.index_add(0, index[:, 0], src)

    @staticmethod
    def symbolic(g, out, index, src):
        return g.op("ScatterND", out, index, src, reduction_s="add")


def _voxel_pooling_rows(
    depth: torch.Tensor,
    context: torch.Tensor | None,
    point: torch.Tensor,
    pixel: torch.Tensor,
    cell: torch.Tensor,
    n_cells: int,
) -> torch.Tensor:
    """:func:`voxel_pooling` as ONNX Runtime runs it fast (used only while exporting).

    Export note: the training form (Gather along the last axis of (B, C, HW), the cell
    index expanded to (B, C, P), ``ScatterElements(add)``) moves one float per index and
    costs ONNX Runtime 1.32 ~100 ms of a ~130 ms encoder on one CPU thread. Here the point
    axis leads, so each Gather and ScatterND index moves a whole (B, C) row, and the
    index stays (P, 1). Points are added to their cell in the same order as
    ``scatter_add`` (ORT's ScatterND reduction runs the indices in order), so the sums
    agree with the training form to float rounding (bit-identical on random inputs).
    """
    B = depth.shape[0]
    d_pts = depth.reshape(B, -1).t().index_select(0, point).unsqueeze(-1)  # (P, B, 1)
    if context is None:
        vals = d_pts  # (P, B, 1): the mass, no gather of ones
    else:
        C = context.shape[1]
        vals = context.reshape(B, C, -1).permute(2, 0, 1).index_select(0, pixel) * d_pts  # (P, B, C)
    out = torch.zeros(n_cells, B, vals.shape[2], dtype=vals.dtype, device=vals.device)
    out = _ScatterAddRows.apply(out, cell.unsqueeze(-1), vals)  # (n_cells, B, C)
    return out.permute(1, 2, 0)  # (B, C, n_cells)


def levelled_pooling(
    depth: torch.Tensor | None,
    context: torch.Tensor | None,
    point: torch.Tensor,
    pixel: torch.Tensor,
    cells: torch.Tensor,
    n_cells: int,
) -> torch.Tensor:
    """:func:`voxel_pooling` with a cell per frame: candidate points (Pc,) go to ``cells`` (B, Pc).

    A cell index of ``n_cells`` drops the point. ``depth`` None pools ones (the point count per
    cell); ``context`` None pools the depth alone. Static shapes throughout, so it exports (while
    exporting, the rows form of :func:`_voxel_pooling_rows`, points leading; a frame's cells are
    offset by ``b * (n_cells + 1)``).
    Returns (B, C, n_cells).
    """
    B, P = cells.shape
    if torch.onnx.is_in_onnx_export():
        # Points as rows (B, Pc, C): ONNX Runtime gathers whole rows of channels-last context fast
        # (a gather along the last axis of (B, C, H*W) took 60 % of the encoder's time).
        vals = (
            torch.ones(B, P, 1, dtype=torch.float32, device=cells.device)
            if depth is None
            else depth.reshape(B, -1).index_select(1, point).unsqueeze(2)
        )  # (B, Pc, 1)
        if context is not None:
            vals = context.reshape(B, context.shape[1], -1).transpose(1, 2).index_select(1, pixel) * vals
        C = vals.shape[2]
        offset = (torch.arange(B, device=cells.device) * (n_cells + 1)).view(B, 1)
        rows = (cells + offset).reshape(-1, 1)  # (B*Pc, 1)
        out = torch.zeros(B * (n_cells + 1), C, dtype=vals.dtype, device=vals.device)
        out = _ScatterAddRows.apply(out, rows, vals.reshape(-1, C))
        return out.view(B, n_cells + 1, C).permute(0, 2, 1)[..., :n_cells]
    vals = (
        torch.ones(B, 1, P, dtype=torch.float32, device=cells.device)
        if depth is None
        else depth.reshape(B, -1).index_select(1, point).unsqueeze(1)
    )  # (B, 1, Pc)
    if context is not None:
        vals = context.reshape(B, context.shape[1], -1).index_select(2, pixel) * vals  # (B, C, Pc)
    C = vals.shape[1]
    out = torch.zeros(B, C, n_cells + 1, dtype=vals.dtype, device=vals.device)
    return out.scatter_add(2, cells.unsqueeze(1).expand(B, C, P), vals)[..., :n_cells]


def voxel_pooling_reference(
    depth: torch.Tensor, context: torch.Tensor, camera: Camera, cfg: NetworkConfig
) -> torch.Tensor:
    """Slow reference pooling: the full outer product, then one frustum point at a time.

    Each point's cell is computed on its own from the camera (not from the precomputed
    index). Same shapes as :func:`voxel_pooling`; use only on tiny inputs.
    """
    B, C = context.shape[:2]
    frustum = depth.unsqueeze(1) * context.unsqueeze(2)  # (B, C, D, Hf, Wf)
    u, v, d = create_frustum(cfg)
    K_inv = np.linalg.inv(camera.K)
    T = np.asarray(camera.T_body_cam)
    out = torch.zeros(B, C, cfg.bev_rows * cfg.bev_cols, dtype=context.dtype, device=context.device)
    for k, dk in enumerate(d):
        for iv, vv in enumerate(v):
            for iu, uu in enumerate(u):
                p_cam = dk * (K_inv @ np.array([uu, vv, 1.0]))
                p_body = T[:3, :3] @ p_cam + T[:3, 3]
                x, y, z = p_body
                r = int(np.floor((x - cfg.x_min) / cfg.cell))
                c = int(np.floor((y - cfg.y_min) / cfg.cell))
                if 0 <= r < cfg.bev_rows and 0 <= c < cfg.bev_cols and cfg.z_min <= z < cfg.z_max:
                    out[:, :, r * cfg.bev_cols + c] += frustum[:, :, k, iv, iu]
    return out


class LiftSplat(nn.Module):
    """Depth/context heads + lift + splat: image features -> BEV features.

    ``forward(feat: (B, F, Hf, Wf), attitude: (B, 2) | None)`` returns ``(bev: (B, C_PV,
    bev_rows, bev_cols), depth: (B, D, Hf, Wf) probabilities)``.

    The depth logits are the 1x1 head's output plus, with ``depth_prior="ground"``,
    ``strength * ground_log_prior`` (a buffer from the camera); ``strength`` is a trained
    scalar when ``depth_prior_learnable``.

    Without ``attitude`` the camera sits at its nominal mount and the precomputed voxel
    indices are used. With it, each frame's frustum is rotated into the levelled frame by
    its body pitch and roll (:func:`attitude_rotation`): the cells of the candidate points
    (those near the grid at the nominal mount) and the ground prior are computed per frame,
    in static shapes (:func:`levelled_pooling`; exports to ONNX).
    """

    def __init__(self, cfg: NetworkConfig, camera: Camera, in_channels: int):
        super().__init__()
        self.cfg = cfg
        D = cfg.depth_bins
        self.depth_head = nn.Conv2d(in_channels, D, 1)
        self.context_head = nn.Conv2d(in_channels, cfg.c_pv, 1)
        if cfg.depth_prior == "ground" and cfg.depth_prior_learnable:
            self.prior_strength = nn.Parameter(torch.tensor(float(cfg.depth_prior_strength)))
        else:
            self.register_buffer("prior_strength", torch.tensor(float(cfg.depth_prior_strength)), persistent=False)
        self.set_camera(camera)

    def set_camera(self, camera: Camera) -> None:
        """(Re)build the camera-dependent buffers on the module's current device."""
        cfg = self.cfg
        dev = self.depth_head.weight.device
        vi = voxel_indices(camera, cfg)
        self.camera = camera
        self.register_buffer("point_idx", torch.from_numpy(vi.point).to(dev), persistent=False)
        self.register_buffer("pixel_idx", torch.from_numpy(vi.pixel).to(dev), persistent=False)
        self.register_buffer("cell_idx", torch.from_numpy(vi.cell).to(dev), persistent=False)
        inv_count = 1.0 / np.maximum(vi.count, 1).astype(np.float32)
        self.register_buffer("inv_count", torch.from_numpy(inv_count).to(dev), persistent=False)
        Hf, Wf = cfg.feature_size
        prior = np.zeros((cfg.depth_bins, Hf, Wf), dtype=np.float32)
        if cfg.depth_prior == "ground":
            prior = ground_log_prior(cfg, ground_depth(camera, cfg)).astype(np.float32)
        self.register_buffer("log_prior", torch.from_numpy(prior).to(dev).unsqueeze(0), persistent=False)
        # The levelled lift's candidates: frustum points near the grid at the nominal mount (float64, so
        # at zero attitude the cells are exactly the precomputed ones).
        u, v, d = create_frustum(cfg)
        rays, centre = body_rays(camera, u, v)
        m = ATTITUDE_MARGIN_M
        pts = get_geometry(camera, cfg)  # (D, Hf, Wf, 3)
        lo = np.array([cfg.x_min, cfg.y_min, cfg.z_min]) - m
        hi = np.array([cfg.x_max, cfg.y_max, cfg.z_max]) + m
        cand = np.nonzero(((pts >= lo) & (pts < hi)).all(-1).reshape(-1))[0]
        self.register_buffer("rays_body", torch.from_numpy(rays).to(dev), persistent=False)  # (Hf, Wf, 3)
        self.register_buffer("cam_centre", torch.from_numpy(centre.copy()).to(dev), persistent=False)  # (3,)
        # int32: the exported encoder stores them (half the bytes of int64; gathers take either)
        cand_point = torch.from_numpy(cand.astype(np.int32)).to(dev)  # (Pc,) into (D, Hf, Wf)
        self.register_buffer("cand_point", cand_point, persistent=False)
        self.register_buffer("cand_pixel", cand_point % (Hf * Wf), persistent=False)  # (Pc,)
        self.register_buffer(
            "bin_depth", torch.from_numpy(np.asarray(d, dtype=np.float64).copy()).to(dev), persistent=False
        )  # (D,)

    def depth_logits(self, feat: torch.Tensor, log_prior: torch.Tensor | None = None) -> torch.Tensor:
        """(B, D, Hf, Wf) depth logits (head + prior; ``log_prior`` (B, D, Hf, Wf) replaces the buffer)."""
        logits = self.depth_head(feat)
        if self.cfg.depth_prior == "ground":
            prior = self.log_prior if log_prior is None else log_prior
            logits = logits + self.prior_strength.to(feat.dtype) * prior.to(feat.dtype)
        return logits

    def levelled_geometry(self, attitude: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Attitudes (B, 2) -> rotations body -> levelled (B, 3, 3) and camera centres (B, 3), float64.

        Attitudes are clamped to +-:data:`ATTITUDE_MAX_RAD` (the candidates' margin covers that).
        """
        att = attitude.detach().to(torch.float64).clamp(-ATTITUDE_MAX_RAD, ATTITUDE_MAX_RAD)
        R = attitude_rotation(att)
        return R, (R @ self.cam_centre.to(R.dtype).unsqueeze(-1)).squeeze(-1)

    def levelled_rays(self, R: torch.Tensor) -> torch.Tensor:
        """Each pixel's ray (B, Hf * Wf, 3) in the levelled frame of frames rotated by R (B, 3, 3)."""
        return self.rays_body.to(R.dtype).reshape(1, -1, 3) @ R.transpose(1, 2)

    def levelled_prior(self, rays: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
        """The ground prior (B, D, Hf, Wf) of the frames' levelled rays and camera centres (B, 3)."""
        Hf, Wf = self.cfg.feature_size
        rz = rays[..., 2].reshape(-1, Hf, Wf)  # (B, Hf, Wf)
        down = rz < -1e-9
        depth = torch.where(down, -centre[:, 2, None, None] / torch.where(down, rz, -torch.ones_like(rz)), torch.inf)
        depth = torch.where(depth > 0, depth, torch.inf)
        return ground_log_prior_torch(self.cfg, depth).float()

    def levelled_cells(self, rays: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
        """BEV cell (B, Pc) of every candidate frustum point of the frames; rows * cols: outside the grid.

        Every frustum point is placed (B, D, Hf * Wf, 3) and the candidates gathered from them, so an
        exported encoder stores the (Pc,) candidate indices and not their points.
        """
        pts = centre[:, None, None] + self.bin_depth.to(rays.dtype).view(1, -1, 1, 1) * rays.unsqueeze(1)
        pts = pts.reshape(rays.shape[0], -1, 3).index_select(1, self.cand_point)  # (B, Pc, 3)
        cell = cell_index(pts, self.cfg)
        return torch.where(cell >= 0, cell, self.cfg.bev_rows * self.cfg.bev_cols)

    def forward(self, feat: torch.Tensor, attitude: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.cfg
        Hf, Wf = cfg.feature_size
        if feat.shape[-2:] != (Hf, Wf):
            raise ValueError(f"features are {tuple(feat.shape[-2:])}, expected {(Hf, Wf)} for the config")
        n_cells = cfg.bev_rows * cfg.bev_cols
        context = self.context_head(feat)  # (B, C, Hf, Wf)
        if attitude is None:
            depth = F.softmax(self.depth_logits(feat), dim=1)  # (B, D, Hf, Wf)
            idx = (self.point_idx, self.pixel_idx, self.cell_idx)
            bev = voxel_pooling(depth, context, *idx, n_cells)  # (B, C, n)
            mass = voxel_pooling(depth, None, *idx, n_cells) if cfg.bev_norm == "mass" else None
            inv_count = self.inv_count
        else:
            if attitude.shape != (feat.shape[0], 2):
                raise ValueError(f"attitude must be (B, 2) pitch, roll in radians, got {tuple(attitude.shape)}")
            R, centre = self.levelled_geometry(attitude)
            rays = self.levelled_rays(R)
            prior = self.levelled_prior(rays, centre) if cfg.depth_prior == "ground" else None
            depth = F.softmax(self.depth_logits(feat, prior), dim=1)
            cells = self.levelled_cells(rays, centre)  # (B, Pc)
            bev = levelled_pooling(depth, context, self.cand_point, self.cand_pixel, cells, n_cells)
            # (the mass and the count are pooled only for the normalisation that uses them)
            mass = (
                levelled_pooling(depth, None, self.cand_point, self.cand_pixel, cells, n_cells)
                if cfg.bev_norm == "mass"
                else None
            )
            inv_count = None
            if cfg.bev_norm == "count":
                inv_count = 1.0 / levelled_pooling(None, None, self.cand_point, self.cand_pixel, cells, n_cells).clamp(
                    min=1
                )
        if cfg.bev_norm == "count":
            bev = bev * inv_count.to(bev.dtype)
        elif cfg.bev_norm == "mass":
            visible = (mass > cfg.bev_mass_min).to(bev.dtype)
            bev = bev / mass.clamp(min=cfg.bev_mass_min)
            mean = (bev * visible).sum(-1, keepdim=True) / visible.sum(-1, keepdim=True).clamp(min=1.0)
            bev = (bev - mean) * visible
        return bev.view(bev.shape[0], cfg.c_pv, cfg.bev_rows, cfg.bev_cols), depth
