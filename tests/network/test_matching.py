"""Keypoints, sampling and matching on hand-made BEV maps, through BEVOdometryNet.match."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from bevfg.geometry import se2, se2_xyt
from network.config import load_camera, load_network_config
from network.keypoints import block_soft_argmax, cell_centres, metres_to_normalised, sample_bilinear
from network.matcher import _normalize_channels, _window_separable, soft_match
from network.model import BEVMaps, BEVOdometryNet


@pytest.fixture(scope="module")
def net():
    cfg = load_network_config("cpu", ["tau_learnable=false"])  # hand-made maps at the paper's fixed tau
    return BEVOdometryNet(cfg, load_camera("sim", cfg)).eval()


def _field(xy: torch.Tensor, n: int = 248, seed: int = 0) -> torch.Tensor:
    """A smooth, distinctive descriptor field of world positions (..., 2) -> (..., n)."""
    g = torch.Generator().manual_seed(seed)
    k = torch.randn(n, 2, generator=g, dtype=torch.float64) * 1.2  # wavelengths of a few metres
    phase = torch.rand(n, generator=g, dtype=torch.float64) * 2 * np.pi
    return torch.cos(xy.to(torch.float64) @ k.T + phase)


def _maps(net, T_wf: np.ndarray, peaks: torch.Tensor, T_wo: np.ndarray | None = None) -> BEVMaps:
    """BEV maps of a frame with pose T_wf in the 'world' (frame i): descriptors from the field.

    With ``T_wo`` (the other frame's pose), W_valid is 0 on cells the other frame does not
    see (what a trained validity head learns); otherwise 1.
    """
    cfg = net.cfg
    ctr = cell_centres(net.grid, torch.float64)  # (rows, cols, 2) in this frame
    T = torch.as_tensor(T_wf)
    world = ctr @ T[:2, :2].T + T[:2, 2]
    desc = _field(world).permute(2, 0, 1).unsqueeze(0)  # (1, 248, rows, cols)
    w_pos = peaks.view(1, 1, cfg.bev_rows, cfg.bev_cols).to(torch.float64)
    valid = torch.ones_like(w_pos)
    if T_wo is not None:
        To = torch.as_tensor(T_wo)
        other = (world - To[:2, 2]) @ To[:2, :2]  # cell centres in the other frame
        lo = torch.tensor([cfg.x_min, cfg.y_min]) + cfg.cell
        hi = torch.tensor([cfg.x_max, cfg.y_max]) - cfg.cell
        valid = ((other > lo) & (other < hi)).all(-1).to(torch.float64).view_as(w_pos)
    return BEVMaps(w_pos, valid, desc)


def _peaks(cfg, seed=1) -> torch.Tensor:
    """Position logits with one sharp peak per block at a random cell."""
    g = torch.Generator().manual_seed(seed)
    logits = torch.zeros(cfg.bev_rows, cfg.bev_cols)
    k = cfg.block
    for r in range(0, cfg.bev_rows, k):
        for c in range(0, cfg.bev_cols, k):
            i, j = torch.randint(1, k - 1, (2,), generator=g)
            logits[r + i, c + j] = 30.0
    return logits


def test_cell_convention_is_centres_everywhere(net):
    grid = net.grid
    ctr = cell_centres(grid)
    np.testing.assert_allclose(ctr[0, 0].numpy(), [grid.x_min + grid.cell / 2, grid.y_min + grid.cell / 2])
    # grid_sample at a cell centre returns exactly that cell's value
    maps = torch.arange(grid.rows * grid.cols, dtype=torch.float64).view(1, 1, grid.rows, grid.cols)
    xy = ctr[[3, 10, 40], [5, 0, 63]].unsqueeze(0).to(torch.float64)
    np.testing.assert_allclose(sample_bilinear(maps, xy, grid)[0, :, 0].numpy(), [3 * 64 + 5, 10 * 64, 40 * 64 + 63])
    # the outer edges map to -1 / +1
    edges = torch.tensor(
        [[grid.x_min, grid.y_min], [grid.x_min + grid.rows * grid.cell, grid.y_min + grid.cols * grid.cell]]
    )
    np.testing.assert_allclose(metres_to_normalised(edges, grid).numpy(), [[-1, -1], [1, 1]], atol=1e-6)


def test_block_soft_argmax_finds_peaks(net):
    cfg = net.cfg
    peaks = _peaks(cfg)
    kp = block_soft_argmax(peaks.view(1, 1, cfg.bev_rows, cfg.bev_cols), net.centres, cfg.block)
    assert kp.shape == (1, cfg.num_keypoints, 2)
    rows, cols = torch.nonzero(peaks, as_tuple=True)
    expected = net.centres[rows, cols]  # nonzero is row-major, as the blocks are
    order = torch.argsort((rows // cfg.block) * (cfg.bev_cols // cfg.block) + cols // cfg.block)
    np.testing.assert_allclose(kp[0].numpy(), expected[order].numpy(), atol=1e-6)


@pytest.mark.parametrize(
    "xyt",
    [(2.0, 0.0, 0.0), (1.6, -0.8, 0.0), (2.8, 1.2, 0.0), (2.0, 0.3, 0.08), (1.0, -0.5, -0.15)],
)
def test_shifted_rotated_copy_gives_matches_and_pose(net, xyt):
    """Map j is frame i's world seen from T_ij: matches land on T_ji p and the pose is T_ij."""
    cfg = net.cfg
    T_ij = se2(*xyt)
    maps_i = _maps(net, np.eye(3), _peaks(cfg), T_wo=T_ij)
    maps_j = _maps(net, T_ij, torch.zeros(cfg.bev_rows, cfg.bev_cols))
    est = net.match(maps_i, maps_j)
    # Keypoints whose true match lies inside map j (with a one-cell margin) must match to T_ji p,
    # up to the sub-cell quantisation of a sharp (tau = 0.01) softmax over cell centres.
    p = est.kpts_i[0].numpy()
    q_true = (p - T_ij[:2, 2]) @ T_ij[:2, :2]  # T_ji p = R^T (p - t)
    lo, hi = np.array([cfg.x_min, cfg.y_min]) + cfg.cell, np.array([cfg.x_max, cfg.y_max]) - cfg.cell
    inside = ((q_true > lo) & (q_true < hi)).all(-1)
    assert inside.sum() > 20
    err = np.linalg.norm(est.kpts_j[0].numpy()[inside] - q_true[inside], axis=-1)
    assert np.median(err) < 0.35 * cfg.cell and err.max() < 0.75 * cfg.cell, f"{xyt}: match errors {err.max():.3f} m"
    if np.allclose(xyt[2], 0) and np.allclose(np.asarray(xyt[:2]) / cfg.cell, np.round(np.asarray(xyt[:2]) / cfg.cell)):
        assert err.max() < 1e-3, f"{xyt}: a whole-cell shift must match exactly"
    # Correct matches are confident; keypoints whose match left the map are switched off by W_valid.
    assert est.weights[0, inside].mean() > 0.5
    assert est.weights[0, ~inside].max() < 1e-6
    got = se2_xyt(est.T_ij[0].numpy())
    np.testing.assert_allclose(got[:2], xyt[:2], atol=0.04, err_msg=f"translation for {xyt}")
    np.testing.assert_allclose(got[2], xyt[2], atol=0.005, err_msg=f"rotation for {xyt}")
    assert bool(est.ok[0])
    assert est.cov.shape == (1, 3, 3) and torch.linalg.eigvalsh(est.cov[0]).min() > 0


def test_window_mask_gives_zero_mass_outside():
    """An identical descriptor outside the window must receive exactly zero probability."""
    from network.keypoints import Grid

    grid = Grid(0.0, -3.2, 0.4, 16, 16)
    ctr = cell_centres(grid, torch.float64)
    desc = torch.full((1, 4, 16, 16), 0.0, dtype=torch.float64)
    desc[0, 1] = 1.0  # every cell looks the same ...
    desc[0, :, 2, 3] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # ... except the true match near the keypoint
    desc[0, :, 14, 14] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # and a decoy far outside the window
    kp = ctr[2, 3].view(1, 1, 2)
    m = soft_match(torch.tensor([[[1.0, 0.0, 0.0, 0.0]]], dtype=torch.float64), desc, kp, ctr, grid, 0.01, 1.0)
    prob = m.prob.view(16, 16)
    assert prob[14, 14] == 0.0
    assert (prob[ctr[..., 0].sub(kp[0, 0, 0]).abs() > 1.0] == 0).all()
    np.testing.assert_allclose(m.xy[0, 0].numpy(), ctr[2, 3].numpy(), atol=1e-9)
    np.testing.assert_allclose(m.score.item(), 1.0, atol=1e-9)


@pytest.mark.parametrize("B", [1, 2])
def test_export_forms_of_window_and_normalisation_match_training_forms(net, B):
    """soft_match's ONNX-export forms: the separable window mask is the same mask exactly
    (cell centres form a grid), the MatMul channel norm equals F.normalize to rounding."""
    cfg, grid = net.cfg, net.grid
    ctr = cell_centres(grid)
    g = torch.Generator().manual_seed(B)
    lo, hi = torch.tensor([grid.x_min, grid.y_min]), torch.tensor([cfg.x_max, cfg.y_max])
    kp = lo + (hi - lo) * torch.rand(B, 64, 2, generator=g)  # anywhere on the grid, edges included
    kp[0, 0] = ctr[3, 5] + torch.tensor([cfg.window_m, -cfg.window_m])  # window edges through centres
    full = ((ctr.reshape(1, 1, -1, 2) - kp.unsqueeze(2)).abs() <= cfg.window_m).all(-1)
    sep = _window_separable(kp, ctr, cfg.window_m)
    assert sep.shape == full.shape == (B, 64, grid.rows * grid.cols)
    assert torch.equal(sep, full), f"B={B}: masks differ in {(sep != full).sum()} cells"
    desc = torch.randn(B, 248, grid.rows * grid.cols, generator=g)
    desc[:, :, 0] = 0.0  # a zero descriptor stays zero (eps), as in F.normalize
    torch.testing.assert_close(_normalize_channels(desc), F.normalize(desc, dim=1), rtol=1e-5, atol=1e-6)


def test_similarity_is_cosine_not_dot_product():
    """Scaling a descriptor does not change the match (normalised cosine similarity)."""
    from network.keypoints import Grid

    grid = Grid(0.0, 0.0, 1.0, 8, 8)
    ctr = cell_centres(grid, torch.float64)
    g = torch.Generator().manual_seed(0)
    desc = torch.randn(1, 16, 8, 8, generator=g, dtype=torch.float64)
    scaled = desc * torch.rand(1, 1, 8, 8, generator=g, dtype=torch.float64).mul(100)
    kp = ctr[3, 4].view(1, 1, 2)
    src = desc[:, :, 3, 4].unsqueeze(1)
    a = soft_match(src, desc, kp, ctr, grid, 0.05, 8.0)
    b = soft_match(5 * src, scaled, kp, ctr, grid, 0.05, 8.0)
    torch.testing.assert_close(a.prob, b.prob)


def test_sub_cell_shift_is_quantised_to_at_most_half_a_cell(net):
    """A pure sub-cell shift snaps every match to the nearest cell centre at tau = 0.01 with
    these sharp hand-made descriptors: the pose error is the rounding, <= half a cell per axis.
    (A known limit of Eq. P2 on a discrete grid; smooth learned descriptors interpolate.)"""
    cfg = net.cfg
    xyt = (3.1, 0.45, 0.0)  # 7.75 and 1.125 cells
    T_ij = se2(*xyt)
    est = net.match(_maps(net, np.eye(3), _peaks(cfg), T_wo=T_ij), _maps(net, T_ij, torch.zeros(64, 64)))
    got = se2_xyt(est.T_ij[0].numpy())
    rounded = np.round(np.asarray(xyt[:2]) / cfg.cell) * cfg.cell
    np.testing.assert_allclose(got[:2], rounded, atol=0.01)
    assert (np.abs(got[:2] - xyt[:2]) <= cfg.cell / 2 + 1e-6).all()
