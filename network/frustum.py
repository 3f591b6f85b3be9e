"""The lift's geometry (paper Sec. III-A): frustum points, their body-frame positions and BEV cells.

Pure functions of the calibration and the grid, in numpy (computed once per camera and
stored as buffers by :class:`network.lift_splat.LiftSplat`), and their torch forms where
the levelled lift needs them per frame: :func:`create_frustum` (pixel centres x depth bins),
:func:`get_geometry` (their body-frame 3-D points through ``K^-1`` and ``T_body_cam``),
:func:`voxel_indices` (which BEV cell each frustum point falls in), the flat-ground depth
prior (:func:`ground_depth`, :func:`ground_log_prior`) and the body attitude's rotation
(:func:`attitude_rotation`).

Pixel convention: pixel centres at integer coordinates (as in ``K``). A frustum cell
(row iv, col iu) at lift stride s covers pixels ``[iu*s, iu*s + s)`` and sits at their
centre ``u = iu*s + (s - 1)/2``. BEV cells: see :class:`network.config.NetworkConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from bevfg.types import Camera
from network.config import NetworkConfig, check_camera

__all__ = [
    "VoxelIndex",
    "attitude_rotation",
    "body_rays",
    "cell_index",
    "create_frustum",
    "get_geometry",
    "ground_depth",
    "ground_log_prior",
    "ground_log_prior_torch",
    "voxel_indices",
]


def create_frustum(cfg: NetworkConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frustum sample positions.

    Returns:
        u: (Wf,) pixel x of the frustum columns; v: (Hf,) pixel y of the rows;
        d: (D,) depth bin centres, metres (camera z).
    """
    s = cfg.lift_stride
    Hf, Wf = cfg.feature_size
    u = np.arange(Wf) * s + (s - 1) / 2.0
    v = np.arange(Hf) * s + (s - 1) / 2.0
    return u, v, cfg.depth_values()


def body_rays(camera: Camera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame directions (Hf, Wf, 3) of K^-1 [u, v, 1] (camera z = 1) and the camera centre (3,)."""
    uu, vv = np.meshgrid(u, v)  # (Hf, Wf)
    pix = np.stack([uu, vv, np.ones_like(uu)], axis=-1)  # (Hf, Wf, 3)
    rays_cam = pix @ np.linalg.inv(np.asarray(camera.K, dtype=np.float64)).T  # z component is 1
    T = np.asarray(camera.T_body_cam, dtype=np.float64)
    return rays_cam @ T[:3, :3].T, T[:3, 3]


def get_geometry(camera: Camera, cfg: NetworkConfig) -> np.ndarray:
    """Body-frame points (D, Hf, Wf, 3), metres, of every frustum cell (pixel centre at bin depth)."""
    u, v, d = create_frustum(cfg)
    rays, centre = body_rays(camera, u, v)
    return centre + d[:, None, None, None] * rays[None]  # (D, Hf, Wf, 3)


def ground_depth(camera: Camera, cfg: NetworkConfig) -> np.ndarray:
    """Camera-z depth (Hf, Wf), metres, where each frustum ray meets the ground z = 0; inf above the horizon."""
    u, v, _ = create_frustum(cfg)
    rays, centre = body_rays(camera, u, v)
    rz = rays[..., 2]
    with np.errstate(divide="ignore"):
        depth = np.where(rz < -1e-9, -centre[2] / np.where(rz < -1e-9, rz, -1.0), np.inf)
    return np.where(depth > 0, depth, np.inf)


def ground_log_prior(cfg: NetworkConfig, d_ground: np.ndarray) -> np.ndarray:
    """Flat-ground Gaussian log-prior (D, Hf, Wf) over the depth bins (0 at the ground depth).

    ``-0.5 ((d - d_g) / sigma)^2`` with ``sigma = max(sigma_rel * d_g, bin spacing at d_g)``,
    clamped below at ``cfg.depth_prior_floor``; zero for pixels whose ground depth lies
    beyond the last bin (sky, horizon, objects far away): no prior there.
    """
    return ground_log_prior_torch(cfg, torch.from_numpy(np.asarray(d_ground, dtype=np.float64))).numpy()


def ground_log_prior_torch(cfg: NetworkConfig, d_ground: torch.Tensor) -> torch.Tensor:
    """:func:`ground_log_prior` on a tensor of ground depths (..., Hf, Wf) -> (..., D, Hf, Wf)."""
    d = torch.as_tensor(cfg.depth_values(), dtype=d_ground.dtype, device=d_ground.device)  # (D,)
    spacing = torch.as_tensor(np.gradient(cfg.depth_values()), dtype=d_ground.dtype, device=d_ground.device)
    finite = torch.isfinite(d_ground) & (d_ground <= d[-1] + spacing[-1])
    dg = torch.where(finite, d_ground, d[-1])
    # the local bin spacing at dg, piecewise linear as np.interp (a count, not searchsorted: it exports to ONNX)
    k = (d <= dg.unsqueeze(-1)).sum(-1).clamp(1, len(d) - 1)
    f = ((dg - d[k - 1]) / (d[k] - d[k - 1])).clamp(0.0, 1.0)
    bin_step = spacing[k - 1] + f * (spacing[k] - spacing[k - 1])
    sigma = torch.maximum(cfg.depth_prior_sigma_rel * dg, bin_step)
    shape = (-1,) + (1,) * 2
    logp = -0.5 * ((d.view(shape) - dg.unsqueeze(-3)) / sigma.unsqueeze(-3)) ** 2  # (..., D, Hf, Wf)
    logp = logp.clamp(min=cfg.depth_prior_floor)
    return torch.where(finite.unsqueeze(-3), logp, torch.zeros_like(logp))


def attitude_rotation(attitude: torch.Tensor) -> torch.Tensor:
    """Body pitch and roll (B, 2) radians -> (B, 3, 3) ``R = Ry(pitch) Rx(roll)``, body -> levelled frame.

    The levelled frame is the body frame with the yaw kept and the ground plane's normal as
    its z axis (the frame of the SE(2) poses). Same Euler order as the simulator's
    ``Rz(yaw) Ry(pitch) Rx(roll)``; a positive pitch tips the nose down.
    """
    p, r = attitude[:, 0], attitude[:, 1]
    cp, sp, cr, sr = torch.cos(p), torch.sin(p), torch.cos(r), torch.sin(r)
    z = torch.zeros_like(p)
    return torch.stack(
        [
            torch.stack([cp, sp * sr, sp * cr], -1),
            torch.stack([z, cr, -sr], -1),
            torch.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


@dataclass(frozen=True)
class VoxelIndex:
    """Precomputed frustum -> BEV assignment of one camera and grid.

    Attributes:
        point: (P,) int64 flat index ``(d * Hf + iv) * Wf + iu`` of each frustum point inside the grid.
        pixel: (P,) int64 flat frustum pixel ``iv * Wf + iu`` of those points.
        cell: (P,) int64 flat BEV cell ``row * bev_cols + col`` they fall in.
        count: (bev_rows * bev_cols,) number of frustum points per cell.
    """

    point: np.ndarray
    pixel: np.ndarray
    cell: np.ndarray
    count: np.ndarray


def cell_index(pts, cfg: NetworkConfig):
    """Flat BEV cell index of body points (..., 3), -1 outside the grid or the z range (numpy or torch)."""
    if isinstance(pts, torch.Tensor):
        r = torch.floor((pts[..., 0] - cfg.x_min) / cfg.cell).long()
        c = torch.floor((pts[..., 1] - cfg.y_min) / cfg.cell).long()
        where = torch.where
    else:
        r = np.floor((pts[..., 0] - cfg.x_min) / cfg.cell).astype(np.int64)
        c = np.floor((pts[..., 1] - cfg.y_min) / cfg.cell).astype(np.int64)
        where = np.where
    z = pts[..., 2]
    inside = (r >= 0) & (r < cfg.bev_rows) & (c >= 0) & (c < cfg.bev_cols) & (z >= cfg.z_min) & (z < cfg.z_max)
    return where(inside, r * cfg.bev_cols + c, -1)


def voxel_indices(camera: Camera, cfg: NetworkConfig) -> VoxelIndex:
    """Assign every frustum point of ``camera`` to its BEV cell (points outside are dropped).

    Points are ordered by cell so the scatter writes memory in order.
    """
    check_camera(cfg, camera)
    pts = get_geometry(camera, cfg)  # (D, Hf, Wf, 3)
    cell = cell_index(pts, cfg).reshape(-1)  # (D*Hf*Wf,)
    point = np.nonzero(cell >= 0)[0]
    order = np.argsort(cell[point], kind="stable")
    point = point[order]
    Hf, Wf = cfg.feature_size
    count = np.bincount(cell[point], minlength=cfg.bev_rows * cfg.bev_cols)
    return VoxelIndex(point=point, pixel=point % (Hf * Wf), cell=cell[point], count=count)
