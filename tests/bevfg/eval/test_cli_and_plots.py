"""`bevfg eval` end to end (run directories, KITTI files, errors) and the PNG plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from bevfg import cli
from bevfg.eval import evaluate
from bevfg.eval.plots import (
    plot_scale_along_path,
    plot_segment_errors,
    plot_trajectories,
    segment_errors_figure,
    trajectories_figure,
)
from bevfg.eval.report import RUN_VARIANTS, read_run_dir
from bevfg.geometry import se3_exp, se3_inverse
from bevfg.io import read_kitti_poses, write_kitti_poses, write_tum
from bevfg.types import Trajectory

from .conftest import curvy_path

PNG = b"\x89PNG\r\n\x1a\n"


def _noisy(P: np.ndarray, seed: int, scale: float = 1.0, sigma: float = 0.01) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = se3_inverse(P[:-1]) @ P[1:]
    steps = steps @ se3_exp(rng.normal(scale=sigma, size=(len(steps), 6)) * [1, 1, 1, 0.05, 0.05, 0.1])
    steps[:, :3, 3] *= scale
    out = [P[0]]
    for s in steps:
        out.append(out[-1] @ s)
    return np.array(out)


@pytest.fixture
def run_dir(tmp_path):
    gt = curvy_path(400, seed=1)
    d = tmp_path / "run"
    write_tum(d / "gt.tum", gt)
    for k, name in enumerate(RUN_VARIANTS):
        est = Trajectory(gt.stamps, _noisy(gt.poses, seed=k, scale=1.0 + 0.02 * (k == 0)))
        write_kitti_poses(d / f"{name}.txt", est.poses)
        write_tum(d / f"{name}.tum", est)
    return d


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 5000


def test_eval_run_directory_writes_table_json_and_plots(run_dir, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["eval", str(run_dir), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("estimate"))
    # every trajectory a run writes, in the order the run prints them
    names = ["raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch"]
    assert [line.split()[0] for line in lines[header + 2 : header + 8]] == names
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc["estimates"]) == names
    raw = doc["estimates"]["raw"]
    assert raw["lengths_source"] == "kitti" and raw["lengths_m"] == [100.0, 200.0, 300.0]
    assert raw["row"]["d_scale"] > doc["estimates"]["batch"]["row"]["d_scale"]  # raw was scaled by 1.02
    for name in ("trajectories", "segment_errors", "scale_along_path"):
        assert _is_png(out / f"{name}.png"), name
    # the numbers are those of the library call
    run = read_run_dir(run_dir, prefer_tum=False)  # index association reads the KITTI files
    r = evaluate(run.gt, run.estimates["raw"])
    assert raw["row"]["rte_pct"] == pytest.approx(r.rte, rel=1e-12)


def test_eval_kitti_files_camera_frame_short_sequence(kitti06_snippet, tmp_path, capsys):
    gt_file = kitti06_snippet / "poses.txt"
    T = read_kitti_poses(gt_file)
    est_file = tmp_path / "est.txt"
    write_kitti_poses(est_file, _noisy(T, seed=0, scale=1.1, sigma=0.003))
    out = tmp_path / "out"
    args = ["eval", str(gt_file), str(est_file), "--camera-frame", "--est-camera-frame", "--out", str(out)]
    assert cli.main([*args, "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "shorter than 200 m" in text and "5,10,15,20,25,30,35,40 m segments" in text
    doc = json.loads((out / "metrics.json").read_text())["estimates"]["est"]
    assert doc["planar"] and doc["lengths_source"] == "auto-short" and doc["lengths_m"][0] == 5.0
    assert 7.0 < doc["row"]["rte_pct"] < 13.0  # scaled by 1.1
    assert doc["row"]["d_scale"] == pytest.approx(np.log2(1.1), abs=0.02)
    assert not (out / "trajectories.png").exists()
    # without --camera-frame the y-down camera poses are not taken as planar body poses
    assert cli.main(["eval", str(gt_file), str(est_file), "--lengths", "10", "20", "30"]) == 0
    text = capsys.readouterr().out
    assert "planar metrics skipped" in text and "RTE planar" not in text


def test_eval_by_time_with_tum_files(tmp_path, capsys):
    gt = curvy_path(300, seed=2)
    write_tum(tmp_path / "gt.tum", gt)
    keep = np.arange(0, 300, 2)
    write_tum(tmp_path / "est.tum", Trajectory(gt.stamps[keep] + 0.003, gt.poses[keep]))
    assert cli.main(["eval", str(tmp_path / "gt.tum"), str(tmp_path / "est.tum"), "--by", "time"]) == 0
    row = capsys.readouterr().out.splitlines()[2].split()
    assert row[0] == "est" and float(row[1]) < 1e-6 and "150" in row


def test_eval_errors_are_one_clear_line(run_dir, tmp_path, capsys):
    gt = curvy_path(100)
    write_kitti_poses(tmp_path / "gt.txt", gt.poses)
    write_kitti_poses(tmp_path / "short.txt", gt.poses[:90])
    assert cli.main(["eval", str(tmp_path / "gt.txt"), str(tmp_path / "short.txt")]) == 2
    err = capsys.readouterr().err
    assert "short: mismatched lengths: ground truth has 100 poses, the estimate 90" in err
    assert "Traceback" not in err
    assert cli.main(["eval", str(tmp_path / "gt.txt"), str(tmp_path / "nope.txt")]) == 2
    assert "nope.txt: trajectory file or run directory not found" in capsys.readouterr().err
    (run_dir / "gt.tum").unlink()
    assert cli.main(["eval", str(run_dir)]) == 2
    assert "ground truth" in capsys.readouterr().err
    assert cli.main(["eval", str(tmp_path / "gt.txt")]) == 2
    assert "no estimate given" in capsys.readouterr().err


def test_plot_functions_write_pngs(tmp_path):
    gt = curvy_path(300)
    ests = {"a": Trajectory(gt.stamps, _noisy(gt.poses, 0)), "b": Trajectory(gt.stamps, _noisy(gt.poses, 1, 0.95))}
    results = {k: evaluate(gt, v) for k, v in ests.items()}
    assert _is_png(plot_trajectories(gt, ests, tmp_path / "t.png"))
    assert _is_png(plot_segment_errors(results, tmp_path / "s.png"))
    assert _is_png(plot_scale_along_path(gt, ests, tmp_path / "d.png"))
    still = Trajectory(gt.stamps, np.repeat(gt.poses[:1], len(gt), axis=0))  # infinite D_scale: no crash
    assert _is_png(plot_scale_along_path(gt, {"still": still, **results}, tmp_path / "d2.png"))


def _demo_like(n: int = 200) -> Trajectory:
    """A long, nearly straight planar path: ~200 m along x, a few metres across."""
    x = np.arange(n, dtype=float)
    P = np.repeat(np.eye(4)[None], n, axis=0)
    P[:, 0, 3], P[:, 1, 3] = x, 3.0 * np.sin(x / 60.0)
    return Trajectory(x * 0.1, P)


def test_trajectory_plot_is_an_equal_aspect_view_that_fits_the_data_and_shows_every_line():
    gt = _demo_like()
    est = Trajectory(gt.stamps, _noisy(gt.poses, 0, sigma=0.002))
    names = ["raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch"]
    ests = {n: (gt if n.startswith("visual") else est) for n in names}  # two identical pairs
    fig = trajectories_figure(gt, ests)
    FigureCanvasAgg(fig).draw()  # the aspect is applied at drawing time
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(names) | {"ground truth"} <= set(lines)
    xy = np.concatenate([gt.poses[:, :2, 3], est.poses[:, :2, 3]])
    span = np.ptp(xy, axis=0).max()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= xy[:, 0].min() and x1 >= xy[:, 0].max() and y0 <= xy[:, 1].min() and y1 >= xy[:, 1].max()
    assert max(xy[:, 0].min() - x0, x1 - xy[:, 0].max(), xy[:, 1].min() - y0, y1 - xy[:, 1].max()) <= 0.1 * span
    assert ax.get_aspect() == 1.0
    bbox = ax.get_window_extent()
    assert bbox.width / bbox.height == pytest.approx((x1 - x0) / (y1 - y0), rel=0.02)  # equal scales
    looks = [(str(lines[n].get_linestyle()), lines[n].get_linewidth(), lines[n].get_marker()) for n in names]
    assert len(set(looks)) == len(names)  # identical trajectories do not hide each other


def test_segment_error_plot_has_one_legend_entry_per_estimate_outside_the_lines():
    from bevfg.geometry import se2_to_se3

    g = curvy_path(80, se3=False)
    gt = Trajectory(g.stamps, se2_to_se3(g.poses))
    names = ["raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch"]
    results = {n: evaluate(gt, Trajectory(gt.stamps, _noisy(gt.poses, k))) for k, n in enumerate(names)}
    assert all(r.rte2d is not None for r in results.values())  # a short planar run: 3-D and SE(2) lines
    fig = segment_errors_figure(results)
    renderer = FigureCanvasAgg(fig).get_renderer()
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 1
    labels = [t.get_text() for t in legends[0].get_texts()]
    assert labels == names
    box = legends[0].get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))
        top = max(np.nanmax(line.get_ydata()) for line in ax.get_lines())
        assert ax.get_ylim()[1] >= 1.1 * top  # the highest marker is not clipped
