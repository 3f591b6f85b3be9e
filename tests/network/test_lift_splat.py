"""Frustum geometry, ground prior and voxel pooling (fast path == reference)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from bevfg.errors import ConfigError
from bevfg.geometry import T_BODY_CAM_FORWARD
from bevfg.types import Camera
from network.config import NetworkConfig, load_camera
from network.frustum import create_frustum, get_geometry, ground_depth, ground_log_prior, voxel_indices
from network.lift_splat import LiftSplat, _voxel_pooling_rows, voxel_pooling, voxel_pooling_reference

TINY = NetworkConfig(
    name="tiny",
    image_width=64,
    image_height=32,
    lift_stride=8,
    depth_min=2.0,
    depth_max=16.0,
    depth_bins=8,
    c_pv=3,
    x_min=0.0,
    x_max=12.8,
    y_min=-6.4,
    y_max=6.4,
    cell=0.8,
    block=4,
    window_m=3.2,
)


def _level_camera(cfg: NetworkConfig, iu: int, iv: int, f: float = 40.0) -> Camera:
    """A level forward camera whose principal point is the centre of frustum cell (iv, iu)."""
    u, v, _ = create_frustum(cfg)
    K = np.array([[f, 0, u[iu]], [0, f, v[iv]], [0, 0, 1.0]])
    return Camera(K, T_BODY_CAM_FORWARD, cfg.image_width, cfg.image_height)


@pytest.mark.parametrize("spacing", ["linear", "inverse"])
def test_fast_pooling_equals_reference(spacing):
    cfg = dataclasses.replace(TINY, depth_spacing=spacing)
    cam = load_camera("sim", cfg)
    g = torch.Generator().manual_seed(0)
    Hf, Wf = cfg.feature_size
    depth = torch.rand(2, cfg.depth_bins, Hf, Wf, generator=g, dtype=torch.float64).softmax(1)
    ctx = torch.randn(2, cfg.c_pv, Hf, Wf, generator=g, dtype=torch.float64)
    vi = voxel_indices(cam, cfg)
    assert len(vi.point) > 0 and vi.count.sum() == len(vi.point)
    fast = voxel_pooling(depth, ctx, *(torch.from_numpy(a) for a in (vi.point, vi.pixel, vi.cell)), len(vi.count))
    ref = voxel_pooling_reference(depth, ctx, cam, cfg)
    assert ref.abs().sum() > 0
    torch.testing.assert_close(fast, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("B", [1, 2, 3])
@pytest.mark.parametrize("with_context", [True, False], ids=["context", "mass"])
def test_export_form_of_pooling_equals_training_form(B, with_context):
    """The ScatterND form written to ONNX sums the same points in the same order as scatter_add."""
    cfg = TINY
    vi = voxel_indices(load_camera("sim", cfg), cfg)
    idx = [torch.from_numpy(a) for a in (vi.point, vi.pixel, vi.cell)]
    g = torch.Generator().manual_seed(B)
    Hf, Wf = cfg.feature_size
    depth = torch.rand(B, cfg.depth_bins, Hf, Wf, generator=g).softmax(1)
    ctx = torch.randn(B, cfg.c_pv, Hf, Wf, generator=g) if with_context else None
    train = voxel_pooling(depth, ctx, *idx, len(vi.count))
    export = _voxel_pooling_rows(depth, ctx, *idx, len(vi.count))
    assert export.shape == train.shape == (B, cfg.c_pv if with_context else 1, len(vi.count))
    torch.testing.assert_close(export, train, rtol=1e-6, atol=1e-6, msg=f"B={B} context={with_context}")


def test_point_at_known_depth_lands_in_expected_cell():
    cfg = TINY
    iu, iv = 3, 1
    cam = _level_camera(cfg, iu, iv)
    Hf, Wf = cfg.feature_size
    vi = voxel_indices(cam, cfg)
    lookup = dict(zip(vi.point.tolist(), vi.cell.tolist(), strict=True))
    for k, d in enumerate(cfg.depth_values()):
        # The principal ray of a level camera at 1.65 m: body point (d, 0, 1.65).
        np.testing.assert_allclose(get_geometry(cam, cfg)[k, iv, iu], [d, 0.0, 1.65], atol=1e-12)
        row, col = int(np.floor(d / cfg.cell)), int(np.floor((0.0 - cfg.y_min) / cfg.cell))
        flat = (k * Hf + iv) * Wf + iu
        if d < cfg.x_max:
            assert lookup[flat] == row * cfg.bev_cols + col, f"depth {d}"
        else:
            assert flat not in lookup, f"depth {d} is beyond the grid but was kept"


def test_points_outside_z_range_are_dropped():
    cfg = dataclasses.replace(TINY, z_min=-1.0, z_max=1.0)  # the principal ray runs at z = 1.65
    iu, iv = 3, 1
    vi = voxel_indices(_level_camera(cfg, iu, iv), cfg)
    _Hf, Wf = cfg.feature_size
    assert not set(vi.pixel.tolist()) & {iv * Wf + iu}


def test_ground_depth_for_known_camera():
    cfg = TINY
    iu, iv = 3, 1
    f = 40.0
    cam = _level_camera(cfg, iu, iv, f)
    dg = ground_depth(cam, cfg)
    _u, v, _ = create_frustum(cfg)
    # Level camera, height h: rows below the principal point meet the ground at d = h f / (v - cy).
    for r in range(cfg.feature_size[0]):
        dv = v[r] - v[iv]
        if dv > 0:
            np.testing.assert_allclose(dg[r], 1.65 * f / dv, rtol=1e-12)
        else:
            assert np.isinf(dg[r]).all(), f"row {r} above the horizon got a ground depth"
    # and the ground point of a frustum ray is on z = 0
    k = 1
    pts = get_geometry(cam, cfg)
    ray = (pts[k, 3, 0] - cam.T_body_cam[:3, 3]) / cfg.depth_values()[k]
    np.testing.assert_allclose(cam.T_body_cam[2, 3] + dg[3, 0] * ray[2], 0.0, atol=1e-12)


def test_ground_prior_peaks_at_the_ground_depth_bin():
    cfg = dataclasses.replace(TINY, depth_bins=57, depth_max=30.0)
    cam = load_camera("sim", cfg)
    dg = ground_depth(cam, cfg)
    prior = ground_log_prior(cfg, dg)
    d = cfg.depth_values()
    below = np.isfinite(dg) & (dg < d[-1])
    assert below.any() and (~below).any()
    peak = d[prior.argmax(0)]
    np.testing.assert_allclose(peak[below], dg[below], atol=(d[1] - d[0]) / 2 + 1e-9)
    assert (prior[:, ~below] == 0).all(), "pixels without a ground intersection must get no prior"
    assert prior.min() >= cfg.depth_prior_floor


def test_lift_module_shapes_and_prior_makes_ground_depth_likely():
    cfg = dataclasses.replace(TINY, depth_prior="ground", depth_max=30.0, depth_bins=57)
    cam = load_camera("sim", cfg)
    lift = LiftSplat(cfg, cam, in_channels=5)
    torch.nn.init.zeros_(lift.depth_head.weight)
    torch.nn.init.zeros_(lift.depth_head.bias)
    for B in (1, 3):
        bev, depth = lift(torch.randn(B, 5, *cfg.feature_size))
        assert bev.shape == (B, cfg.c_pv, cfg.bev_rows, cfg.bev_cols)
        assert depth.shape == (B, cfg.depth_bins, *cfg.feature_size)
    dg = ground_depth(cam, cfg)
    d = cfg.depth_values()
    expected = (depth[0] * torch.tensor(d).view(-1, 1, 1)).sum(0).detach().numpy()
    below = np.isfinite(dg) & (dg < 20)
    np.testing.assert_allclose(expected[below], dg[below], rtol=0.1)


def test_camera_of_wrong_size_is_rejected():
    cam = load_camera("sim")  # 640x192, config expects 64x32
    with pytest.raises(ConfigError, match="input_camera"):
        voxel_indices(cam, TINY)


def test_set_camera_rebuilds_indices():
    lift = LiftSplat(TINY, _level_camera(TINY, 3, 1), in_channels=4)
    n_level = lift.point_idx.numel()
    lift.set_camera(load_camera("sim", TINY))
    assert lift.point_idx.numel() != n_level
    assert lift.camera.K[0, 0] != 40.0
