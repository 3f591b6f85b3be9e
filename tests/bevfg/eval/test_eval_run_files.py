"""`bevfg eval` on the files of a run: strided and partial estimates against a full ground-truth
file, --camera-frame on the ground truth only, the camera mount, and fast file reading."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from bevfg import cli
from bevfg.errors import InputFileError
from bevfg.eval import associate, evaluate
from bevfg.eval.report import FRAMES_FILE, read_run_dir, run_frame_ids, write_camera_mount
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, se2_exp, se3_to_se2
from bevfg.io import read_kitti_poses, read_trajectory, write_kitti_poses, write_tum
from bevfg.types import Trajectory


def _planar_run(T_wb: np.ndarray, frames: np.ndarray, seed: int = 0) -> np.ndarray:
    """A planar estimate (K, 3, 3) at ``frames``: the ground truth's SE(2) steps, noisy, chained."""
    rng = np.random.default_rng(seed)
    G = se3_to_se2(T_wb[frames])
    steps = np.linalg.inv(G[:-1]) @ G[1:] @ se2_exp(rng.normal(size=(len(frames) - 1, 3)) * [0.02, 0.01, 2e-3])
    out = [np.eye(3)]
    for s in steps:
        out.append(out[-1] @ s)
    return np.array(out)


def _write_run(d, frames, est, edges: bool = False):
    """A run directory as `bevfg run` writes it: raw.txt/.tum and frames.txt (or only edges.csv)."""
    d.mkdir(parents=True, exist_ok=True)
    write_kitti_poses(d / "raw.txt", est)
    write_tum(d / "raw.tum", Trajectory(frames * 0.1, est))
    if edges:
        lines = ["i,j,x"] + [f"{i},{j},0.0" for i, j in itertools.pairwise(frames)]
        (d / "edges.csv").write_text("\n".join(lines) + "\n")
    else:
        (d / FRAMES_FILE).write_text("".join(f"{k}\n" for k in frames))
    return d / "raw.txt"


@pytest.mark.parametrize("edges", [False, True], ids=["frames.txt", "edges.csv"])
def test_a_strided_run_scores_against_the_full_ground_truth_file(kitti06_snippet, tmp_path, capsys, edges):
    gt_file = kitti06_snippet / "poses.txt"  # 51 camera-0 poses
    T_wb = camera_to_body(read_kitti_poses(gt_file))
    frames = np.arange(0, 51, 3)  # 17 poses, as a run with stride 3
    est = _planar_run(T_wb, frames)
    raw = _write_run(tmp_path / "run", frames, est, edges=edges)
    np.testing.assert_array_equal(run_frame_ids(tmp_path / "run"), frames)
    out = tmp_path / "out"
    assert cli.main(["eval", str(gt_file), str(raw), "--camera-frame", "--out", str(out), "--no-plots"]) == 0
    doc = json.loads((out / "metrics.json").read_text())["estimates"]["raw"]
    assert doc["association"] == "frame" and doc["n_gt"] == 51 and doc["n_matched"] == 17
    # the same numbers as the library on the ground truth at those frames, scored on camera-0 poses
    gt = Trajectory(np.arange(51) * 0.1, T_wb)
    ref = evaluate(gt.select(frames), Trajectory(frames * 0.1, est), T_body_cam=T_BODY_CAM_FORWARD)
    assert doc["row"]["rte_pct"] == pytest.approx(ref.rte, rel=1e-9)
    assert doc["row"]["rte2d_pct"] == pytest.approx(ref.rte2d.rte_pct, rel=1e-9)
    assert doc["protocol"] == "devkit-3d" and doc["rte3d_camera_frame"]
    # --camera-frame converts the ground truth only: the body-frame estimate is not turned again
    assert doc["row"]["rte2d_pct"] < 5.0
    text = capsys.readouterr().out
    assert "RTE planar %" in text and "on camera poses" in text


def test_a_partial_run_and_the_errors_of_frame_association(tmp_path):
    gt = Trajectory(np.arange(100) * 0.1, np.repeat(np.eye(4)[None], 100, axis=0))
    gt.poses[:, 0, 3] = np.arange(100.0)
    est = gt.select(np.arange(20, 60, 2))
    a = associate(gt, est, by="frame")
    np.testing.assert_array_equal(a.gt_index, np.arange(20, 60, 2))
    assert a.n_matched == 20 and a.max_dt == 0.0
    with pytest.raises(Exception, match="2 of 20 estimate frames have no ground truth"):
        associate(gt.select(np.arange(0, 56)), est, by="frame")


def test_index_association_without_frame_ids_says_what_to_do(kitti06_snippet, tmp_path, capsys):
    gt_file = kitti06_snippet / "poses.txt"
    est = _planar_run(camera_to_body(read_kitti_poses(gt_file)), np.arange(0, 51, 3))
    write_kitti_poses(tmp_path / "loose.txt", est)  # no run directory around it
    assert cli.main(["eval", str(gt_file), str(tmp_path / "loose.txt"), "--camera-frame"]) == 2
    assert "mismatched lengths: ground truth has 51 poses, the estimate 17" in capsys.readouterr().err


def test_a_run_directory_is_scored_on_its_cameras_poses(tmp_path, capsys):
    n = 400
    rng = np.random.default_rng(3)
    G = np.repeat(np.eye(4)[None], n, axis=0)
    G[:, 0, 3] = np.arange(n, dtype=float)
    G[:, 2, 3] = 2.0 * np.sin(np.arange(n) / 40.0)  # hills: 3-D ground truth
    gt = Trajectory(np.arange(n) * 0.1, G)
    frames = np.arange(n)
    est = _planar_run(G, frames, seed=int(rng.integers(100)))
    d = tmp_path / "run"
    _write_run(d, frames, est)
    write_tum(d / "gt.tum", gt)
    write_kitti_poses(d / "gt.txt", gt.poses)
    write_camera_mount(d, T_BODY_CAM_FORWARD)
    run = read_run_dir(d)
    np.testing.assert_allclose(run.T_body_cam, T_BODY_CAM_FORWARD)
    assert cli.main(["eval", str(d), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())["estimates"]["raw"]
    ref = evaluate(gt, Trajectory(gt.stamps, est), T_body_cam=T_BODY_CAM_FORWARD)
    assert doc["row"]["rte_pct"] == pytest.approx(ref.rte, rel=1e-9) and doc["rte3d_camera_frame"]


def test_trajectory_reading_one_parse_same_errors(tmp_path):
    P = np.repeat(np.eye(4)[None], 5, axis=0)
    P[:, 0, 3] = np.arange(5.0)
    rows = [" ".join(f"{v:.6f}" for v in p[:3].reshape(-1)) for p in P]
    f = tmp_path / "p.txt"
    f.write_text("# header\n\n" + "\n".join(rows) + "\n")
    np.testing.assert_array_equal(read_trajectory(f).poses, P)
    bad = rows.copy()
    bad[3] = bad[3].replace("1.000000", "2.000000", 1)  # the rotation of the 4th pose, on line 6
    f.write_text("# header\n\n" + "\n".join(bad) + "\n")
    with pytest.raises(InputFileError, match=r"p.txt:6: rotation part is not a rotation"):
        read_trajectory(f)
    bad = rows.copy()
    bad[2] = bad[2] + " 7"  # 13 numbers on line 5
    f.write_text("# header\n\n" + "\n".join(bad) + "\n")
    with pytest.raises(InputFileError, match=r"p.txt:5: expected 8 or 12 numbers in a trajectory line, found 13"):
        read_trajectory(f)
    bad = rows.copy()
    bad[1] = bad[1].replace("0.000000", "zero", 1)
    f.write_text("\n".join(bad) + "\n")
    with pytest.raises(InputFileError, match=r"p.txt:2: non-numeric value 'zero'"):
        read_trajectory(f)
    bad = rows.copy()
    bad[4] = bad[4].replace("0.000000", "nan", 1)
    f.write_text("\n".join(bad) + "\n")
    with pytest.raises(InputFileError, match=r"p.txt:5: non-finite value"):
        read_trajectory(f)
    tum = tmp_path / "t.tum"
    tum.write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n1 2 0 0 0 0 0 1\n")
    with pytest.raises(InputFileError, match=r"t.tum:3: timestamps are not strictly increasing"):
        read_trajectory(tum)
    f.write_text(rows[0] + "\n" + "0 0 0 0 0 0 0 1\n")  # a KITTI line then a TUM line
    with pytest.raises(InputFileError, match=r"p.txt:2: lines hold different numbers of values \(8 and 12\)"):
        read_trajectory(f)
