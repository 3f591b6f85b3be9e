"""The CLI registry: help lists every command, unbuilt commands say so, errors are clean."""

from __future__ import annotations

import subprocess
import sys

import pytest

from bevfg import cli


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


def test_unknown_command():
    with pytest.raises(SystemExit) as e:
        cli.main(["frobnicate"])
    assert e.value.code == 2


def test_every_registered_command_has_help():
    for name, (module, _) in cli.COMMANDS.items():
        mod = cli._load(name)
        if mod is None:
            continue
        assert callable(mod.add_arguments) and callable(mod.run), module
        r = subprocess.run([sys.executable, "-m", "bevfg", name, "--help"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert f"bevfg {name}" in r.stdout


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "bevfg", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "bevfg" in r.stdout


def test_warnings_of_a_command_are_one_plain_line_each(monkeypatch, capsys):
    import logging
    import types
    import warnings

    mod = types.ModuleType("fake_warning_command")
    mod.add_arguments = lambda parser: None

    def run(args):
        warnings.warn("frame 39 skipped: corrupt image", stacklevel=1)
        logging.getLogger("graph.smoother").warning("frame 42: frame 39 is missing (gap in frame ids)")
        return 0

    mod.run = run
    monkeypatch.setitem(sys.modules, "fake_warning_command", mod)
    monkeypatch.setitem(cli.COMMANDS, "fake", ("fake_warning_command", "warns"))
    assert cli.main(["fake"]) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "bevfg fake: warning: frame 39 skipped: corrupt image",
        "bevfg fake: warning: frame 42: frame 39 is missing (gap in frame ids)",
    ]
    assert not logging.getLogger("graph").handlers  # the CLI's handler is gone afterwards
