"""The ``bevfg`` command line: every subcommand is registered here, in one place.

A subcommand lives in ``bevfg/commands/<name>.py`` and defines

- ``add_arguments(parser: argparse.ArgumentParser) -> None``
- ``run(args: argparse.Namespace) -> int`` (the exit status)

and its module docstring's first paragraph is its ``--help`` description. Modules are
imported only when their command runs (``bevfg --help`` stays fast and does not import
torch or GTSAM). Errors bevfg raises on purpose (:class:`bevfg.errors.BevfgError`) are
printed as one clear line with exit status 2, not as a traceback; warnings (UserWarning and
the ``graph`` logger's) as one plain line each, ``bevfg COMMAND: warning: ...``, without the
source location.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
import warnings

from bevfg import __version__
from bevfg.errors import BevfgError

#: name -> (module, one-line summary). The order is the order of ``bevfg --help``.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("bevfg.commands.sim", "render synthetic driving sequences (KITTI layout, wheel/IMU logs)"),
    "data": ("bevfg.commands.data", "inspect datasets on disk (KITTI, NCLT, Oxford RobotCar, sim)"),
    "train": ("bevfg.commands.train", "train the BEV-DWPVO front end from a config"),
    "adapt": ("bevfg.commands.adapt", "fine-tune a model on your own unlabelled footage (speed or geometric labels)"),
    "export": ("bevfg.commands.export", "export a checkpoint to ONNX (encoder + matcher) with a model card"),
    "run": ("bevfg.commands.run", "run odometry over one recorded sequence: trajectories, metrics, plots"),
    "fuse": ("bevfg.commands.fuse", "the graph back end alone: wheel/IMU logs and/or a run's edges.csv"),
    "eval": ("bevfg.commands.eval", "evaluate trajectories against ground truth (RTE, RRE, ATE, D_scale)"),
    "batch": ("bevfg.commands.batch", "run many sequences/configs, resumable, with a summary table"),
    "bench": ("bevfg.commands.bench", "run the speed benchmarks of bench/"),
}


def _top_parser() -> argparse.ArgumentParser:
    lines = [f"  {name:<8} {summary}" for name, (_, summary) in COMMANDS.items()]
    parser = argparse.ArgumentParser(
        prog="bevfg",
        description="bevfg: monocular BEV visual odometry with a GTSAM sliding-window back end.",
        epilog="commands:\n" + "\n".join(lines) + "\n\nRun 'bevfg COMMAND --help' for the options of one command.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"bevfg {__version__}")
    parser.add_argument("command", nargs="?", help="one of: " + ", ".join(COMMANDS))
    return parser


def _load(name: str):
    module_name, _ = COMMANDS[name]
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name == module_name:
            return None
        raise


def _write_line(text: str, file=None) -> None:
    """One line on stderr (or ``file``) that does not break a progress bar."""
    from tqdm import tqdm

    tqdm.write(text, file=file or sys.stderr)


class _LineHandler(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        _write_line(self.format(record))


@contextlib.contextmanager
def _plain_warnings(command: str):
    """Within the block, print UserWarnings and the ``graph`` logger's warnings as
    ``bevfg COMMAND: warning: MESSAGE`` lines on stderr (other warnings as usual)."""
    prefix = f"bevfg {command}: warning: "
    handler = _LineHandler()
    handler.setFormatter(logging.Formatter(prefix + "%(message)s"))
    graph_log = logging.getLogger("graph")
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, UserWarning):
                return shown(message, category, filename, lineno, file, line)
            _write_line(prefix + str(message), file)

        warnings.showwarning = show
        graph_log.addHandler(handler)
        try:
            yield
        finally:
            graph_log.removeHandler(handler)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0].startswith("-"):
        top.parse_args(argv)  # handles --help / --version and exits
        top.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        top.error(f"unknown command {name!r} (choose from {', '.join(COMMANDS)})")
    module = _load(name)
    if module is None:
        print(f"bevfg {name}: not built yet (module {COMMANDS[name][0]} does not exist)", file=sys.stderr)
        return 3
    doc = (module.__doc__ or COMMANDS[name][1]).strip()
    parser = argparse.ArgumentParser(
        prog=f"bevfg {name}", description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    module.add_arguments(parser)
    if any(a.dest == "overrides" for a in parser._actions):  # trailing key=value overrides may follow any flag
        args = parser.parse_intermixed_args(rest)
    else:
        args = parser.parse_args(rest)
    try:
        with _plain_warnings(name):
            return int(module.run(args) or 0)
    except BevfgError as e:
        print(f"bevfg {name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"bevfg {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
