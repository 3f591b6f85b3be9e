"""One override syntax: trailing key=value on run/batch (run options or graph values), --set, --config."""

from __future__ import annotations

import pytest

from bevfg import cli
from bevfg.commands.overrides import RUN_OPTION_KEYS, apply_run_overrides, split_overrides
from bevfg.errors import ConfigError
from bevfg.pipeline.run import RunOptions


def test_keys_reach_run_options_or_the_graph_config():
    run, graph = split_overrides(
        ["stride=2", "wheel=auto", "end=null", "lengths=[50, 100]", "window=30", "graph.visual.kernel=cauchy",
         "wheel.sigma_v=0.1"]
    )  # fmt: skip
    assert run == {"stride": 2, "wheel": "auto", "end": None, "lengths": [50, 100]}
    assert graph == ["window=30", "visual.kernel=cauchy", "wheel.sigma_v=0.1"]


def test_apply_run_overrides_sets_options_and_keeps_graph_overrides():
    opts = apply_run_overrides(RunOptions(graph_overrides=("window=10",)), ["stride=2", "graph=wheel", "window=30"])
    assert (opts.stride, opts.graph) == (2, "wheel")
    assert opts.graph_overrides == ("window=10", "window=30")  # the last one wins when the config is loaded


@pytest.mark.parametrize("key", ["nosuchkey", "visual.nokey", "graph.nokey"])
def test_unknown_key_names_it_and_the_valid_ones(key):
    with pytest.raises(ConfigError) as e:
        apply_run_overrides(RunOptions(), [f"{key}=1"])
    msg = str(e.value)
    assert repr(key.removeprefix("graph.")).strip("'") in msg
    assert "stride" in msg  # a run option
    assert "allowed:" in msg  # and the graph config's keys at that level


def test_wrong_type_names_the_key():
    with pytest.raises(ConfigError, match="stride: expected an integer"):
        apply_run_overrides(RunOptions(), ["stride=fast"])


def test_every_run_option_but_the_graph_overrides_is_a_key():
    assert "graph_overrides" not in RUN_OPTION_KEYS and {"stride", "wheel", "frontend", "plots"} <= set(RUN_OPTION_KEYS)


@pytest.mark.parametrize("command", ["run", "batch"])
@pytest.mark.parametrize("form", [["nosuchkey=1"], ["--set", "nosuchkey=1"]])
def test_run_and_batch_refuse_an_unknown_key_before_any_work(
    tiny_sim_root, tmp_path, monkeypatch, capsys, command, form
):
    from bevfg.pipeline import run as run_mod

    calls = []
    monkeypatch.setattr(run_mod, "run_sequence", lambda *a, **k: calls.append(a))
    seq = tiny_sim_root / "sequences" / "00" if command == "run" else tiny_sim_root
    out = tmp_path / "out"
    assert cli.main([command, str(seq), "--out", str(out), "--no-progress", *form]) == 2
    err = capsys.readouterr().err
    assert "'nosuchkey'" in err and "stride" in err and "Traceback" not in err, err
    assert calls == [] and not out.exists()


def test_trailing_overrides_may_come_between_flags(tiny_sim_root, tmp_path, monkeypatch):
    from bevfg.commands import run as run_cmd
    from bevfg.pipeline import run as run_mod

    seen = {}

    def fake(seq, out, opts, progress=True):
        seen["opts"] = opts
        raise SystemExit(0)

    monkeypatch.setattr(run_mod, "run_sequence", fake)
    argv = ["run", str(tiny_sim_root / "sequences" / "00"), "window=30", "--out", str(tmp_path / "o"), "stride=2"]
    with pytest.raises(SystemExit):
        cli.main([*argv, "--config", "wheel", "--set", "max_visual_edges=1"])
    opts = seen["opts"]
    assert (opts.stride, opts.graph) == (2, "wheel")
    assert set(opts.graph_overrides) == {"window=30", "max_visual_edges=1"}
    assert run_cmd.RUN_OPTION_KEYS == RUN_OPTION_KEYS


def test_train_takes_the_config_as_argument_or_flag(capsys):
    assert cli.main(["train", "--config", "bevdwpvo-cpu_stage1", "nosuch=1"]) == 2
    assert "unknown key 'nosuch'" in capsys.readouterr().err
    assert cli.main(["train", "bevdwpvo-cpu_stage1", "--config", "bevdwpvo-cpu_stage1"]) == 2
    assert "once" in capsys.readouterr().err


def _fuse_opts(monkeypatch, argv):
    """The FuseOptions and OUT that `bevfg fuse ARGV` would fuse with (the fuse itself not run)."""
    from bevfg.pipeline import fuse as fuse_mod

    seen = {}

    def fake(out, opts):
        seen.update(out=out, opts=opts)
        raise SystemExit(0)

    monkeypatch.setattr(fuse_mod, "fuse", fake)
    with pytest.raises(SystemExit):
        cli.main(["fuse", *argv])
    return seen["opts"]


def test_fuse_takes_trailing_overrides_config_and_set(tmp_path, monkeypatch):
    out = str(tmp_path / "o")
    argv = ["--run", "r", "window=30", "--out", out, "rate=20", "wheel=auto", "graph.sensors.visual=false"]
    opts = _fuse_opts(monkeypatch, [*argv, "--config", "wheel_gyro", "--set", "max_visual_edges=1"])
    assert (opts.run_dir, opts.rate, opts.wheel, opts.graph) == ("r", 20.0, "auto", "wheel_gyro")
    assert set(opts.graph_overrides) == {"window=30", "sensors.visual=false", "max_visual_edges=1"}
    opts = _fuse_opts(monkeypatch, ["--out", out, "--graph", "wheel", "graph=wheel_gyro", "lengths=[5, 10]"])
    assert (opts.graph, opts.lengths, opts.graph_overrides) == ("wheel_gyro", (5.0, 10.0), ())


@pytest.mark.parametrize("form", [["nosuchkey=1"], ["--set", "nosuchkey=1"], ["sequence.x=1"]])
def test_fuse_refuses_an_unknown_key_before_any_work(tmp_path, monkeypatch, capsys, form):
    from bevfg.pipeline import fuse as fuse_mod

    calls = []
    monkeypatch.setattr(fuse_mod, "fuse", lambda *a, **k: calls.append(a))
    out = tmp_path / "out"
    assert cli.main(["fuse", "--run", str(tmp_path), "--out", str(out), *form]) == 2
    err = capsys.readouterr().err
    key = form[-1].split("=")[0]
    assert f"'{key}'" in err and "a fuse option" in err and "rate" in err and "Traceback" not in err, err
    assert calls == [] and not out.exists()
