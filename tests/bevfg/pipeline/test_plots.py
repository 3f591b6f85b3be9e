"""The run's figures: which trajectories are drawn, the BEV match plot's colour bars."""

from __future__ import annotations

import numpy as np

from bevfg.pipeline import report
from bevfg.pipeline.plots import bev_matches_figure, plot_bev_matches, trajectories_no_gt_figure
from bevfg.types import Trajectory

NAMES = ("raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch")


def _trajs(n: int = 50) -> dict[str, Trajectory]:
    out = {}
    for k, name in enumerate(NAMES):
        P = np.repeat(np.eye(4)[None], n, axis=0)
        P[:, 0, 3], P[:, 1, 3] = np.arange(n) * 1.0, 0.1 * k * np.arange(n) / n
        out[name] = Trajectory(np.arange(n) * 0.1, P)
    return out


def test_the_run_plots_every_trajectory_online_included(tmp_path, monkeypatch):
    from bevfg.eval import plots

    drawn = {}
    monkeypatch.setattr(plots, "plot_trajectories", lambda gt, ests, path: drawn.setdefault("gt", list(ests)))
    monkeypatch.setattr(plots, "plot_scale_along_path", lambda *a, **k: None)
    trajs = _trajs()
    report.write_plots(tmp_path, trajs["raw"], trajs, {}, None, {})
    assert drawn["gt"] == list(NAMES)
    monkeypatch.setattr(
        "bevfg.pipeline.plots.plot_trajectories_no_gt", lambda ests, path: drawn.setdefault("no_gt", list(ests))
    )
    report.write_plots(tmp_path, None, trajs, {}, None, {})
    assert drawn["no_gt"] == list(NAMES)


def test_trajectories_without_ground_truth_fit_an_equal_aspect_view():
    trajs = _trajs()
    fig = trajectories_no_gt_figure(trajs)
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.get_lines()] == list(NAMES)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert -3.0 < x0 < 0.0 and 49.0 < x1 < 52.0 and -3.0 < y0 < 0.0 and 0.5 < y1 < 3.5
    assert ax.get_aspect() == 1.0


def test_the_bev_match_plot_explains_its_grey_background(tmp_path):
    rng = np.random.default_rng(0)
    w_valid = rng.uniform(size=(64, 48))
    kp_i = rng.uniform([0, -6], [16, 6], size=(30, 2))
    kp_j = kp_i + 0.3
    fig = bev_matches_figure(w_valid, kp_i, kp_j, rng.uniform(size=30), (0.0, 16.0, -6.0, 6.0))
    bars = [ax.get_ylabel() for ax in fig.axes[1:]]
    assert any("W_valid" in b and "validity" in b for b in bars) and any("match weight" in b for b in bars)
    grey = fig.axes[0].get_images()[0]
    assert grey.get_cmap().name == "gray" and grey.get_clim() == (0, 1)
    png = plot_bev_matches(w_valid, kp_i, kp_j, np.ones(30), (0.0, 16.0, -6.0, 6.0), tmp_path / "m.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
