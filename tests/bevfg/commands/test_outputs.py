"""Output behaviour shared by the commands: plain progress lines in a pipe, the OUT refusal rule,
no empty plots/ after an interrupted run, the same trajectories from the same command twice."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

from bevfg import cli
from bevfg.commands.outdir import check_out_dir
from bevfg.errors import BevfgError
from bevfg.progress import LineProgress, progress_bar

REPO = Path(__file__).resolve().parents[3]


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_line_progress_prints_a_plain_line_per_interval_and_one_at_the_end():
    buf, clock = io.StringIO(), _Clock()
    bar = LineProgress(total=100, desc="run 00", unit="frame", file=buf, interval_s=10.0, clock=clock)
    for _ in range(100):
        clock.t += 0.5  # 2 frames/s: 50 s in all
        bar.update(1)
    bar.close()
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue()
    assert len(lines) == 6  # at 10, 20, 30, 40, 50 s, and the closing line
    assert lines[0] == "run 00: 20/100 frame (20%), 2.00 frame/s, 10 s"
    assert lines[-1] == "run 00: done 100/100 frame (100%), 2.00 frame/s, 50 s"


def test_progress_bar_is_tqdm_on_a_terminal_only():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert isinstance(progress_bar(range(3), file=io.StringIO(), leave=False), LineProgress)
    from tqdm import tqdm

    bar = progress_bar(range(3), file=Tty(), leave=False)
    assert isinstance(bar, tqdm)
    bar.close()


def test_out_dir_rule(tmp_path):
    check_out_dir(tmp_path / "new", "run")  # missing: fine
    (tmp_path / "empty").mkdir()
    check_out_dir(tmp_path / "empty", "export")  # empty: fine
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    (run_dir / "metrics.json").write_text("{}")
    with pytest.raises(BevfgError, match=r"earlier `bevfg run`.*--force"):
        check_out_dir(run_dir, "run")  # run does not resume: its own results are refused
    with pytest.raises(BevfgError, match="results of `bevfg run`, not those of `bevfg sim`"):
        check_out_dir(run_dir, "sim")
    check_out_dir(run_dir, "run", force=True)
    sim_root = tmp_path / "s"
    (sim_root / "sequences").mkdir(parents=True)
    check_out_dir(sim_root, "sim")  # sim resumes its own results
    batch = tmp_path / "b"
    (batch / "default" / "00").mkdir(parents=True)
    (batch / "default" / "00" / "metrics.json").write_text("{}")
    check_out_dir(batch, "batch")  # an unfinished batch (no summary yet) resumes
    adapted = tmp_path / "a"
    (adapted / "train").mkdir(parents=True)
    (adapted / "train" / "last.ckpt").write_text("")
    check_out_dir(adapted, "adapt")  # an interrupted adaptation resumes
    other = tmp_path / "o"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    for command in ("run", "batch", "sim", "train", "adapt", "export"):
        with pytest.raises(BevfgError, match=r"other files \(notes.txt\).*--force"):
            check_out_dir(other, command)


def test_run_refuses_a_used_out_before_any_work(tiny_sim_root, tmp_path, monkeypatch, capsys):
    from bevfg.pipeline import run as run_mod

    calls = []

    def fake(*a, **k):
        calls.append(a)
        raise KeyboardInterrupt  # stop here: the check passed and the run would start

    monkeypatch.setattr(run_mod, "run_sequence", fake)
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("an earlier run")
    seq = str(tiny_sim_root / "sequences" / "00")
    assert cli.main(["run", seq, "--out", str(out), "--frontend", "ipm"]) == 2
    assert "--force" in capsys.readouterr().err and calls == []
    assert cli.main(["run", seq, "--out", str(out), "--frontend", "ipm", "--force"]) == 130 and len(calls) == 1


def test_an_interrupted_run_leaves_no_plots_dir(tiny_sim_root, tmp_path, monkeypatch):
    from bevfg.pipeline import run as run_mod

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_mod, "_odometry_loop", interrupted)
    out = tmp_path / "out"
    seq = str(tiny_sim_root / "sequences" / "00")
    assert cli.main(["run", seq, "--out", str(out), "--frontend", "ipm", "--no-progress"]) == 130
    assert not (out / "plots").exists()


@pytest.mark.slow
def test_piped_run_progress_has_no_carriage_returns(tiny_sim_root, tmp_path):
    seq = str(tiny_sim_root / "sequences" / "00")
    cmd = [sys.executable, "-m", "bevfg", "run", seq, "--out", str(tmp_path / "o"), "--frontend", "ipm", "--no-plots"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and "\r" not in r.stdout
    assert "run 00: done 40/40 frame (100%)" in r.stderr


@pytest.fixture(scope="module")
def tiny_model(tiny_sim_root, tmp_path_factory):
    """A random-weight tiny model exported (ONNX pair) for the tiny sequence's camera."""
    import torch

    from bevfg.config import to_dict
    from bevfg.data import open_sequence
    from network.checkpoint import CHECKPOINT_FORMAT, camera_to_dict
    from network.config import load_network_config
    from network.model import BEVOdometryNet
    from network.package import package_model
    from tests.conftest import TINY_NET

    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", TINY_NET)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, seq.camera.resized(cfg.image_width, cfg.image_height)).eval()
    tmp = tmp_path_factory.mktemp("det_model")
    state = {"format": CHECKPOINT_FORMAT, "network_config": to_dict(cfg), "camera": camera_to_dict(net.camera),
             "model": net.state_dict(), "train_config": {}}  # fmt: skip
    torch.save(state, tmp / "x.ckpt")
    return package_model(tmp / "x.ckpt", tmp / "model")


def test_the_encoder_runs_on_one_thread_by_default(tiny_model):
    from network.onnx_runner import OnnxOdometry

    runner = OnnxOdometry(tiny_model / "encoder.onnx", tiny_model / "matcher.onnx", threads=2)
    assert runner.encoder.get_session_options().intra_op_num_threads == 1
    assert runner.matcher.get_session_options().intra_op_num_threads == 2
    free = OnnxOdometry(tiny_model / "encoder.onnx", tiny_model / "matcher.onnx", threads=2, deterministic=False)
    assert free.encoder.get_session_options().intra_op_num_threads == 2


@pytest.mark.slow
def test_the_same_run_twice_gives_the_same_bytes(tiny_sim_root, tiny_model, tmp_path):
    from bevfg.pipeline.run import RunOptions, run_sequence

    seq = tiny_sim_root / "sequences" / "00"
    opts = RunOptions(frontend="bev-dwpvo", model=str(tiny_model), wheel="auto", plots=False)
    for name in ("a", "b"):
        run_sequence(seq, tmp_path / name, opts, progress=False)
    files = ["raw.txt", "online.txt", "smoothed.txt", "batch.txt", "visual_batch.txt", "edges.csv"]
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_fuse_refuses_a_used_out_unless_forced(tmp_path, monkeypatch, capsys):
    from bevfg.pipeline import fuse as fuse_mod

    calls = []

    def fake(out, opts):
        calls.append(out)
        raise KeyboardInterrupt  # stop here: the check passed and the fuse would start

    monkeypatch.setattr(fuse_mod, "fuse", fake)
    run_dir, other = tmp_path / "r", tmp_path / "o"
    run_dir.mkdir()
    (run_dir / "edges.csv").write_text("i,j\n")  # an earlier run's (or fuse's) results
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    argv = ["fuse", "--run", str(run_dir), "--out"]
    assert cli.main([*argv, str(run_dir)]) == 2
    assert "earlier `bevfg run` or `bevfg fuse`; give --force" in capsys.readouterr().err
    assert cli.main([*argv, str(other)]) == 2
    assert "other files (notes.txt)" in capsys.readouterr().err and calls == []
    assert cli.main([*argv, str(other), "--force"]) == 130 and calls == [str(other)]
    assert cli.main([*argv, str(tmp_path / "new")]) == 130 and len(calls) == 2
