"""`bevfg fuse`: the back end alone, from logs only, from a run directory's edges.csv, or both."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bevfg.cli import main as cli_main
from bevfg.geometry import se2
from bevfg.io import read_tum, write_imu_csv, write_tum, write_wheel_csv
from bevfg.io.atomic import atomic_write_text
from bevfg.pipeline.fuse import FuseOptions, fuse, read_edges_csv
from bevfg.pipeline.run import edges_csv_text
from bevfg.types import Trajectory, WheelLog
from graph.config import load_graph_config
from graph.simulate import VisualSimConfig, simulate_imu_log, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

N = 80


def _truth():
    """A 10 Hz drive: 8 m/s with a left turn of 0.3 rad/s in the middle third."""
    stamps = np.arange(N) * 0.1
    rate = np.where((stamps > 2.7) & (stamps < 5.3), 0.3, 0.0)
    theta = np.concatenate([[0.0], np.cumsum(rate[:-1] * 0.1)])
    x = np.concatenate([[0.0], np.cumsum(0.8 * np.cos(theta[:-1] + rate[:-1] * 0.05))])
    y = np.concatenate([[0.0], np.cumsum(0.8 * np.sin(theta[:-1] + rate[:-1] * 0.05))])
    return stamps, se2(x, y, theta)


def _ate(tr: Trajectory, gt: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((tr.poses[:, :2, -1] - gt[:, :2, -1]) ** 2, axis=1))))


@pytest.fixture
def logs(tmp_path):
    """A speed-only wheel log, an ideal gyro and ground truth written to files."""
    stamps, gt = _truth()
    rng = np.random.default_rng(1)
    wheel = simulate_wheel_log(stamps, gt, rng, 100.0)
    imu = simulate_imu_log(stamps, gt, rng, 100.0)
    speed = write_wheel_csv(tmp_path / "speed.csv", WheelLog(wheel.t, wheel.v, None))
    gyro = write_imu_csv(tmp_path / "imu.csv", imu)
    gt_file = write_tum(tmp_path / "gt.tum", Trajectory(stamps, gt))
    return stamps, gt, speed, gyro, gt_file


def test_fuse_from_a_speed_and_gyro_log_is_dead_reckoning(tmp_path, logs, capsys):
    stamps, gt, speed, gyro, gt_file = logs
    out = tmp_path / "dr"
    args = ["fuse", "--wheel", str(speed), "--imu", str(gyro), "--gt", str(gt_file), "--graph", "wheel_gyro"]
    assert cli_main([*args, "--out", str(out)]) == 0
    assert "batch" in capsys.readouterr().out
    for name in ("raw", "online", "smoothed", "batch", "gt"):
        tr = read_tum(out / f"{name}.tum")
        np.testing.assert_allclose(tr.stamps, stamps, atol=1e-9)
    # Noise-free speed and gyro: dead reckoning through the graph is the truth (up to the
    # samples that straddle a frame stamp: 2 cm over the 64 m).
    assert _ate(read_tum(out / "batch.tum"), gt) < 0.05
    assert _ate(read_tum(out / "online.tum"), gt) < 0.05
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run"]["fused"] == ["sensors.wheel=true", "sensors.gyro=true", "sensors.visual=false"]
    assert metrics["run"]["graph_stats"]["wheel_factors"] == N - 1
    assert set(metrics["metrics"]) == {"raw", "online", "smoothed", "batch"}
    for f in ("metrics.txt", "report.md", "config.yaml", "edges.csv", "batch.txt"):
        assert (out / f).is_file(), f
    assert "# bevfg fuse" in (out / "report.md").read_text()
    assert (out / "plots" / "trajectories.png").is_file()


def _run_dir(tmp_path, stamps, gt, seed: int = 3):
    """A run directory as `bevfg run` leaves it: edges.csv (noisy visual edges) and gt.tum."""
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(base=(0.05, 0.02, 0.004)), np.random.default_rng(seed))
    flat = [e for es in edges for e in es]
    run = tmp_path / "run"
    run.mkdir()
    gt_poses = {k: p for k, p in enumerate(gt)}
    atomic_write_text(run / "edges.csv", edges_csv_text(flat, dict(enumerate(stamps)), gt_poses))
    write_tum(run / "gt.tum", Trajectory(stamps, gt))
    return run, edges


@pytest.mark.slow
def test_fuse_from_a_run_directory_re_runs_the_graph_on_its_edges(tmp_path, logs):
    stamps, gt, speed, gyro, _ = logs
    run, edges = _run_dir(tmp_path, stamps, gt)
    back, back_stamps = read_edges_csv(run / "edges.csv")
    assert len(back) == sum(map(len, edges)) and sorted(back_stamps) == list(range(N))
    np.testing.assert_allclose(back[5].T_ij, edges[back[5].j][back[5].j - back[5].i - 1].T_ij, atol=1e-8)
    res = fuse(tmp_path / "vis", FuseOptions(run_dir=str(run), plots=False))
    # The same graph fed directly: the same batch solution.
    s = SlidingWindowSmoother(load_graph_config("default"), log_warnings=False)
    for k in range(N):
        s.add_frame(k, stamps[k], edges[k])
    np.testing.assert_allclose(res.trajectories["batch"].poses, s.batch().poses, atol=1e-6)
    assert set(res.metrics) == {"raw", "online", "smoothed", "batch"}  # gt.tum of the run
    opts = FuseOptions(run_dir=str(run), wheel=str(speed), imu=str(gyro), graph="wheel_gyro", plots=False)
    both = fuse(tmp_path / "both", opts)
    assert {"visual_smoothed", "visual_batch"} <= set(both.trajectories)
    vis_err = _ate(both.trajectories["visual_batch"], gt)
    np.testing.assert_allclose(vis_err, _ate(res.trajectories["batch"], gt), rtol=1e-6)
    for name in ("online", "smoothed", "batch"):  # 0.26, 0.23, 0.21 m against 0.47 m
        assert _ate(both.trajectories[name], gt) < 0.75 * vis_err, name


def test_a_gap_in_the_log_is_bridged_and_reported(tmp_path, logs):
    stamps, gt, _, gyro, _ = logs
    rng = np.random.default_rng(1)
    wheel = simulate_wheel_log(stamps, gt, rng, 100.0)
    keep = (wheel.t < 3.0) | (wheel.t > 5.0)  # 2 s without wheel samples
    gap = write_wheel_csv(tmp_path / "gap.csv", WheelLog(wheel.t[keep], wheel.v[keep], wheel.omega[keep]))
    run, _ = _run_dir(tmp_path, stamps, gt)
    opts = FuseOptions(run_dir=str(run), wheel=str(gap), imu=str(gyro), graph="wheel_gyro", plots=False)
    res = fuse(tmp_path / "gap", opts)
    info = json.loads((tmp_path / "gap" / "metrics.json").read_text())["run"]
    assert len(res.trajectories["batch"]) == N  # no frame dropped
    assert len(info["sensor_notes"]) >= 20 and "gap of 2.0" in info["sensor_notes"][0]
    assert "sensor notes" in (tmp_path / "gap" / "report.md").read_text()
    with pytest.raises(Exception, match="nothing to fuse"):
        fuse(tmp_path / "none", FuseOptions(imu=str(gyro)))
