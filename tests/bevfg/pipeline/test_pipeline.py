"""End to end: bevfg run / batch on a tiny simulated sequence; streaming use; bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bevfg import cli
from bevfg.data import open_sequence
from bevfg.errors import BevfgError, InputFileError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.geometry import se2_exp, se2_relative
from bevfg.io import read_kitti_poses, read_tum, write_kitti_poses
from bevfg.pipeline.batch import jobs_from_spec, run_batch, summarize
from bevfg.pipeline.odometry import Odometry
from bevfg.pipeline.run import RunOptions, run_sequence
from bevfg.types import RelativePose
from graph.config import load_graph_config

SIGMA = np.array([0.05, 0.03, 0.004])  # m, m, rad per edge


class OracleFrontEnd(FrontEnd):
    """Ground truth plus noise drawn from the stated covariance: a front end with known errors."""

    name = "oracle"
    description = "ground truth plus noise of the stated covariance"

    def __init__(self, seq, seed=0):
        self.gt = seq.gt_se2
        self.rng = np.random.default_rng(seed)

    def encode(self, image, k, t, attitude=None):
        assert image.ndim == 3 and image.dtype == np.uint8 and attitude is None
        return FrameCode(k, t, None)

    def match(self, ci, cj, prior=None):
        assert prior is None
        T = se2_relative(self.gt[ci.k], self.gt[cj.k]) @ se2_exp(self.rng.normal(size=3) * SIGMA)
        return RelativePose(ci.k, cj.k, T, np.diag(SIGMA**2), 1.0, True, {"noise": 1.0})


@pytest.fixture()
def seq_dir(tiny_sim_root, tmp_path) -> Path:
    """A private copy of the tiny sequence (tests may damage it)."""
    dst = tmp_path / "data"
    shutil.copytree(tiny_sim_root, dst)
    return dst / "sequences" / "00"


def test_run_writes_every_output(seq_dir, tmp_path):
    seq = open_sequence(seq_dir)
    out = tmp_path / "run"
    res = run_sequence(seq_dir, out, RunOptions(wheel="auto", lengths=(5, 10, 15)), False, OracleFrontEnd(seq))
    names = ["raw", "online", "smoothed", "batch", "visual_smoothed", "visual_batch", "gt"]
    for n in names:
        assert len(read_kitti_poses(out / f"{n}.txt")) == len(seq), n
        assert len(read_tum(out / f"{n}.tum")) == len(seq), n
    for f in ("edges.csv", "metrics.json", "metrics.txt", "config.yaml", "report.md"):
        assert (out / f).is_file(), f
    for f in ("trajectories.png", "scale.png", "segment_errors.png"):
        assert (out / "plots" / f).stat().st_size > 1000, f
    edges = np.genfromtxt(out / "edges.csv", delimiter=",", names=True)
    K = load_graph_config("default").max_visual_edges
    assert len(edges) == sum(min(k, K) for k in range(len(seq)))
    assert np.all(edges["j"] > edges["i"]) and np.all(np.isfinite(edges["gt_x"]))
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    for n in ("raw", "smoothed", "batch"):
        row = metrics[n]["row"]
        assert all(np.isfinite(row[k]) for k in ("rte_pct", "rre_deg_per_100m", "ate_se3_mean_m")), n
    # Multi-interval edges and wheel fusion: smoothing must not be worse than the raw chain.
    assert metrics["smoothed"]["row"]["rte_pct"] <= metrics["raw"]["row"]["rte_pct"]
    assert metrics["batch"]["row"]["ate_se3_mean_m"] <= metrics["raw"]["row"]["ate_se3_mean_m"]
    assert "raw" in res.table and "smoothed" in res.table


def test_streaming_step_by_step(seq_dir):
    seq = open_sequence(seq_dir)
    odo = Odometry(OracleFrontEnd(seq, seed=1), load_graph_config("default"))
    poses = [odo.step(seq.image(k), seq.stamps[k]) for k in range(len(seq))]
    assert all(p.shape == (3, 3) for p in poses)
    end_err = np.linalg.norm(poses[-1][:2, 2] - seq.gt_se2[-1][:2, 2])
    assert end_err < 0.05 * max(np.linalg.norm(seq.gt_se2[-1][:2, 2]), 1.0)
    tr = odo.trajectories()
    assert set(tr) == {"raw", "online", "smoothed", "batch"}
    np.testing.assert_array_equal(tr["raw"].frame_ids, np.arange(len(seq)))


def test_skip_edges_beyond_the_front_ends_baseline_are_not_matched(seq_dir):
    seq = open_sequence(seq_dir)
    gt = seq.gt_se2
    step = np.hypot(*np.diff(gt[:, :2, 2], axis=0).T)  # (N-1,) metres between consecutive frames
    limit = float(np.median(step) * 1.5)  # allows ~1 frame gap, rarely 2: skip edges mostly too long
    fe = OracleFrontEnd(seq, seed=2)
    fe.max_baseline_m = limit
    calls = []
    match = fe.match
    fe.match = lambda ci, cj, prior=None: calls.append((ci.k, cj.k)) or match(ci, cj, prior)
    odo = Odometry(fe, load_graph_config("default"))
    for k in range(len(seq)):
        odo.step(seq.image(k), seq.stamps[k])
    dist = {(i, j): float(np.linalg.norm(se2_relative(gt[i], gt[j])[:2, 2])) for i, j in calls}
    consecutive = [ij for ij in calls if ij[1] - ij[0] == 1]
    skips = [ij for ij in calls if ij[1] - ij[0] > 1]
    assert len(consecutive) == len(seq) - 1  # the consecutive edge is always matched
    # Skip edges are matched only when their motion (predicted, with small noise) is within the limit.
    assert all(dist[ij] < limit * 1.1 for ij in skips)
    K = load_graph_config("default").max_visual_edges
    offered = sum(min(k, K) for k in range(len(seq))) - (len(seq) - 1)
    assert odo.log.beyond_baseline == offered - len(skips) > 0
    far = [(i, j) for j in range(len(seq)) for i in range(max(0, j - K), j - 1)]
    n_far = sum(np.linalg.norm(se2_relative(gt[i], gt[j])[:2, 2]) > limit * 1.1 for i, j in far)
    assert odo.log.beyond_baseline >= n_far


def test_stride_keeps_real_frame_ids(seq_dir, tmp_path):
    seq = open_sequence(seq_dir)
    res = run_sequence(seq_dir, tmp_path / "r", RunOptions(stride=3, plots=False), False, OracleFrontEnd(seq))
    np.testing.assert_array_equal(res.trajectories["raw"].frame_ids, np.arange(0, len(seq), 3))
    assert res.metrics["raw"]["n_matched"] == len(range(0, len(seq), 3))
    # the run's 3-D ground truth, its frames and its camera mount: `bevfg eval` on the strided
    # run against the sequence's full ground truth gives the run's own numbers
    assert np.array_equal(np.loadtxt(tmp_path / "r" / "frames.txt"), np.arange(0, len(seq), 3))
    write_kitti_poses(tmp_path / "full_gt.txt", seq.gt_poses)
    rc = cli.main(
        ["eval", str(tmp_path / "full_gt.txt"), str(tmp_path / "r" / "raw.txt"), "--out", str(tmp_path / "e")]
    )
    assert rc == 0
    doc = json.loads((tmp_path / "e" / "metrics.json").read_text())["estimates"]["raw"]
    assert doc["association"] == "frame" and doc["n_matched"] == res.metrics["raw"]["n_matched"]
    assert doc["protocol"] == res.metrics["raw"]["protocol"] == "devkit-3d"
    for key in ("rte_pct", "rte2d_pct", "ate_se3_rmse_m", "ate_se2_rmse_m"):
        assert doc["row"][key] == pytest.approx(res.metrics["raw"]["row"][key], rel=1e-6), key


def test_corrupt_frame_is_skipped_and_reported(seq_dir, tmp_path):
    seq = open_sequence(seq_dir)
    (seq_dir / "image_2" / "000017.png").write_bytes(b"not a png")
    res = run_sequence(seq_dir, tmp_path / "r", RunOptions(plots=False), False, OracleFrontEnd(seq))
    assert [k for k, _ in res.skipped] == [17]
    assert "000017.png" in res.skipped[0][1]
    assert 17 not in res.trajectories["raw"].frame_ids and len(res.trajectories["raw"]) == len(seq) - 1
    report = (tmp_path / "r" / "report.md").read_text()
    assert "skipped frames (1)" in report and "000017.png" in report


def test_a_skipped_frame_is_reported_once_by_its_frame_number(seq_dir, tmp_path, caplog):
    """With a stride the graph counts in keys, not frames; with wheel fusion two smoothers run.
    The skip warning and the gap warning name the corrupt frame, and the gap is told once."""
    seq = open_sequence(seq_dir)
    (seq_dir / "image_2" / "000018.png").write_bytes(b"not a png")
    opts = RunOptions(stride=3, wheel="auto", plots=False)
    with pytest.warns(UserWarning) as caught:
        res = run_sequence(seq_dir, tmp_path / "r", opts, False, OracleFrontEnd(seq))
    assert "visual_batch" in res.trajectories  # the visual-only smoother ran too
    skips = [str(w.message) for w in caught if "skipped" in str(w.message)]
    assert len(skips) == 1 and skips[0].startswith("frame 18 skipped:") and "000018.png" in skips[0]
    gaps = [r.getMessage() for r in caplog.records if "missing" in r.getMessage()]
    assert gaps == ["frame 21: frame 18 is missing (gap in frame ids)"]


def test_bad_sequence_dirs(seq_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputFileError, match="not a recognised sequence directory"):
        run_sequence(empty, tmp_path / "o1", RunOptions(), False, object())
    for p in (seq_dir / "image_2").glob("*.png"):
        p.unlink()
    with pytest.raises(BevfgError, match="image"):
        run_sequence(seq_dir, tmp_path / "o2", RunOptions(), False, object())


def test_missing_calibration(seq_dir, tmp_path):
    (seq_dir / "meta.yaml").unlink()
    (seq_dir / "calib.txt").unlink()
    with pytest.raises(BevfgError):
        run_sequence(seq_dir, tmp_path / "o", RunOptions(), False, object())


def test_batch_resumes_after_interrupt(tiny_sim_root, tmp_path, monkeypatch):
    from bevfg.pipeline import run as run_mod

    root = tmp_path / "data"
    for name in ("00", "01", "02"):
        shutil.copytree(tiny_sim_root / "sequences" / "00", root / "sequences" / name)
        (root / "poses").mkdir(exist_ok=True)
        shutil.copy(tiny_sim_root / "poses" / "00.txt", root / "poses" / f"{name}.txt")
    seqs = {name: open_sequence(root / "sequences" / name) for name in ("00", "01", "02")}
    original = run_mod.run_sequence
    calls, interrupt = [], {"on": "01"}

    def fake_run(seq_dir, out, opts, progress=True, frontend=None):
        name = Path(seq_dir).name
        calls.append(name)
        if name == interrupt["on"]:
            Path(out).mkdir(parents=True, exist_ok=True)
            (Path(out) / "raw.txt").write_text("half written")
            raise KeyboardInterrupt  # Ctrl-C in the middle of a job
        return original(seq_dir, out, opts, False, OracleFrontEnd(seqs[name]))

    monkeypatch.setattr(run_mod, "run_sequence", fake_run)
    jobs, _ = jobs_from_spec(root, RunOptions(plots=False, lengths=(5, 10)))
    assert [j.name for j in jobs] == ["00", "01", "02"]
    out = tmp_path / "batch"
    with pytest.raises(KeyboardInterrupt):
        run_batch(jobs, out, progress=False)
    assert (out / "default" / "00" / "metrics.json").is_file()
    assert not (out / "default" / "01").exists() and not list((out / "default").glob(".01.tmp-*"))
    mtime = (out / "default" / "00" / "metrics.json").stat().st_mtime_ns
    calls.clear()
    interrupt["on"] = None
    table, summary = run_batch(jobs, out, progress=False)
    assert calls == ["01", "02"]  # the finished job is not redone
    assert (out / "default" / "00" / "metrics.json").stat().st_mtime_ns == mtime
    assert not summary["failed"] and "default/average of 3" in table
    assert (out / "summary.txt").is_file() and json.loads((out / "summary.json").read_text())["means"]


def test_batch_summary_names_its_columns_as_the_run_tables_do():
    from bevfg.eval import COLUMNS

    row = {"rte_pct": 1.0, "ate_se3_rmse_m": 2.5, "ate_se3_mean_m": 2.0, "ate_sim3_rmse_m": 1.5, "rte2d_pct": 0.5}
    table, summary = summarize({"v/00": {"status": "done", "metrics": {"batch": row}}})
    header, _, job_line, mean_line = table.splitlines()
    for key in ("rte_pct", "ate_se3_rmse_m", "ate_se3_mean_m", "ate_sim3_rmse_m", "ate_sim3_mean_m", "rte2d_pct"):
        assert COLUMNS[key][0] in header, key  # "ATE SE3 rmse m", "ATE SE3 mean m", "RTE planar %", ...
    cells = job_line.split()[2:]
    assert cells[:6] == ["1.00", "-", "2.500", "2.000", "1.500", "-"]
    assert mean_line.startswith("v/average of 1") and mean_line.split()[-13:] == job_line.split()[-13:]
    assert summary["means"]["v/batch"]["ate_se3_mean_m"] == 2.0 and summary["means"]["v/batch"]["rte2d_pct"] == 0.5


def test_batch_yaml_variants(tiny_sim_root, tmp_path):
    spec = tmp_path / "batch.yaml"
    spec.write_text(
        f"sequences: [{tiny_sim_root}]\nvariants:\n  visual: {{}}\n  wheel: {{wheel: auto, graph: wheel}}\n"
    )
    jobs, out = jobs_from_spec(spec)
    assert out is None and [(j.variant, j.options.wheel) for j in jobs] == [("visual", ""), ("wheel", "auto")]
    spec.write_text(f"sequences: [{tiny_sim_root}]\nvariants:\n  bad: {{whel: auto}}\n")
    with pytest.raises(BevfgError, match="unknown key 'whel'"):
        jobs_from_spec(spec)


def test_batch_variant_graph_overrides_add_to_the_command_lines(tiny_sim_root, tmp_path):
    spec = tmp_path / "batch.yaml"
    spec.write_text(
        f"sequences: [{tiny_sim_root}]\nvariants:\n  plain: {{}}\n"
        "  tuned: {graph_overrides: [window=10, visual.kernel=cauchy]}\n"
    )
    jobs, _ = jobs_from_spec(spec, RunOptions(graph_overrides=("window=30",)))
    got = {j.variant: j.options.graph_overrides for j in jobs}
    assert got == {"plain": ("window=30",), "tuned": ("window=10", "visual.kernel=cauchy", "window=30")}


def test_batch_variant_runs_on_its_listed_sequences(tiny_sim_root, tmp_path):
    spec = tmp_path / "batch.yaml"
    name = jobs_from_spec(tiny_sim_root)[0][0].name
    spec.write_text(
        f"sequences: [{tiny_sim_root}]\nvariants:\n  all: {{}}\n  some: {{wheel: auto, sequences: ['{name}']}}\n"
    )
    jobs, _ = jobs_from_spec(spec)
    assert [(j.variant, j.name) for j in jobs] == [("all", name), ("some", name)]
    spec.write_text(f"sequences: [{tiny_sim_root}]\nvariants:\n  some: {{sequences: [nosuch]}}\n")
    with pytest.raises(BevfgError, match=f"no sequence named 'nosuch' \\(sequences: {name}\\)"):
        jobs_from_spec(spec)


class LevelledOracle(OracleFrontEnd):
    """An oracle that, like a levelled network, needs each frame's pitch and roll; it records them."""

    needs_attitude = True

    def __init__(self, seq, seed=0):
        super().__init__(seq, seed)
        self.attitudes = {}

    def encode(self, image, k, t, attitude=None):
        assert attitude is not None
        self.attitudes[k] = np.asarray(attitude)
        return super().encode(image, k, t)


def test_the_run_feeds_a_levelled_front_end_the_gyros_pitch_and_roll(seq_dir, tmp_path):
    from bevfg.attitude import BIAS_WINDOW_S, LEAK_S
    from network.dataset import frame_attitude

    seq = open_sequence(seq_dir)
    assert seq.imu is not None and seq.imu.three_axis  # the simulator logs all three axes
    fe = LevelledOracle(seq)
    run_sequence(seq_dir, tmp_path / "run", RunOptions(plots=False), False, fe)
    frames = sorted(fe.attitudes)
    assert frames == list(range(len(seq)))
    got, true = np.array([fe.attitudes[k] for k in frames]), frame_attitude(seq, frames)
    assert np.degrees(true[:, 0]).std() > 0.05  # the body does pitch
    assert np.degrees(np.abs(got - true)).max() < 0.5  # gyro bias x leak: an offset of a few tenths at most
    step = np.degrees(np.abs(np.diff(got - true, axis=0))).max()
    assert step < 0.05, step  # what the lift needs: the change between frames
    info = json.loads((tmp_path / "run" / "metrics.json").read_text())["run"]["attitude"]
    assert info["leak_s"] == LEAK_S and info["bias_window_s"] == BIAS_WINDOW_S and "IMU log" in info["source"]


def test_a_levelled_front_end_without_a_three_axis_gyro_is_refused(seq_dir, tmp_path):
    lines = (seq_dir / "imu.csv").read_text().splitlines()
    z_only = [",".join(line.split(",")[:2]) for line in lines]  # t, gyro_z
    (seq_dir / "imu.csv").write_text("\n".join(z_only) + "\n")
    seq = open_sequence(seq_dir)
    with pytest.raises(BevfgError, match="gyro_x and gyro_y"):
        run_sequence(seq_dir, tmp_path / "run", RunOptions(plots=False), False, LevelledOracle(seq))
    (seq_dir / "imu.csv").unlink()
    with pytest.raises(BevfgError, match="no IMU log; give --imu"):
        run_sequence(seq_dir, tmp_path / "run2", RunOptions(plots=False), False, LevelledOracle(seq))
    # A three-axis log given with --imu serves (here: the simulator's, written elsewhere).
    full = tmp_path / "imu3.csv"
    full.write_text("\n".join(lines) + "\n")
    fe = LevelledOracle(open_sequence(seq_dir))
    run_sequence(seq_dir, tmp_path / "run3", RunOptions(plots=False, imu=str(full)), False, fe)
    assert len(fe.attitudes) == len(fe.gt)


def test_the_default_is_the_ground_refined_levelled_model_where_a_three_axis_gyro_is_logged():
    from bevfg.pipeline.run import DEFAULT_MODEL, DEFAULT_MODELS, LEVELLED_MODEL, resolve_frontend, resolve_model
    from bevfg.types import ImuLog

    t = np.arange(5) * 0.01
    z_only, xyz = ImuLog(t, t), ImuLog(t, t, t, t)
    assert LEVELLED_MODEL.is_dir()
    assert RunOptions().frontend == "auto"
    assert resolve_frontend(RunOptions(), xyz) == "bev-dwpvo-ground"
    assert resolve_frontend(RunOptions(), z_only) == resolve_frontend(RunOptions(), None) == "bev-dwpvo"
    assert resolve_frontend(RunOptions(model="mine"), xyz) == "bev-dwpvo"  # a model of one's own: the network
    assert resolve_frontend(RunOptions(frontend="ipm"), xyz) == "ipm"  # a named one is kept
    assert resolve_model(RunOptions(), xyz) == str(LEVELLED_MODEL)
    assert resolve_model(RunOptions(frontend="bev-dwpvo"), xyz) == str(LEVELLED_MODEL)
    assert resolve_model(RunOptions(), z_only) == str(DEFAULT_MODEL)
    assert resolve_model(RunOptions(), None) == str(DEFAULT_MODEL)
    assert resolve_model(RunOptions(model="mine"), xyz) == "mine"
    assert resolve_model(RunOptions(frontend="bev-regress"), xyz) == str(DEFAULT_MODELS["bev-regress"])


def test_a_front_end_that_takes_a_prior_gets_the_predicted_motion_of_each_skip_edge(seq_dir):
    """takes_prior: skip edges are matched with match(..., prior=T_ij), the motion that the online
    poses and the new consecutive edge predict; consecutive edges without one."""
    seq = open_sequence(seq_dir)
    fe = OracleFrontEnd(seq, seed=3)
    fe.takes_prior = True
    priors = {}
    match = fe.match

    def spy(ci, cj, prior=None):
        priors[(ci.k, cj.k)] = prior
        return match(ci, cj)

    fe.match = spy
    odo = Odometry(fe, load_graph_config("default"))
    online = [odo.step(seq.image(k), seq.stamps[k]) for k in range(len(seq))]
    edges = {(e.i, e.j): e.T_ij for e in odo.log.edges}
    skips = {ij: p for ij, p in priors.items() if ij[1] - ij[0] > 1}
    assert skips and all(p is None for ij, p in priors.items() if ij[1] - ij[0] == 1)
    for (i, j), p in skips.items():
        want = np.linalg.inv(online[i]) @ online[j - 1] @ edges[(j - 1, j)]
        np.testing.assert_allclose(p, want, atol=1e-9)


@pytest.mark.parametrize(
    "flags, named",
    [
        (["--set", "nosuchkey=1"], "nosuchkey"),
        (["--graph", "nosuchgraph"], "nosuchgraph"),
        (["--frontend", "nosuchfrontend"], "nosuchfrontend"),
        (["--model", "no/such/model.pt"], "no/such/model.pt"),
    ],
)
def test_batch_refuses_bad_options_before_any_job_runs(tiny_sim_root, tmp_path, monkeypatch, capsys, flags, named):
    from bevfg import cli
    from bevfg.pipeline import run as run_mod

    calls = []
    monkeypatch.setattr(run_mod, "run_sequence", lambda *a, **k: calls.append(a))
    out = tmp_path / "out"
    assert cli.main(["batch", str(tiny_sim_root), "--out", str(out), "--no-progress", *flags]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err, err
    assert calls == [] and not out.exists()  # stopped before the first job, not once per job


def test_batch_yaml_names_the_variant_with_a_bad_override(tiny_sim_root, tmp_path):
    spec = tmp_path / "batch.yaml"
    spec.write_text(f"sequences: [{tiny_sim_root}]\nvariants:\n  ok: {{}}\n  odd: {{graph_overrides: [nosuchkey=1]}}\n")
    with pytest.raises(BevfgError, match=r"variants\.odd.*nosuchkey"):
        jobs_from_spec(spec)
