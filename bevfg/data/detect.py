"""Layout detection: ``open_sequence`` (one directory) and ``list_sequences`` (a dataset root)."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path

from bevfg.data import kitti
from bevfg.data.base import Sequence
from bevfg.errors import InputFileError, MissingFileError

__all__ = ["LAYOUTS", "detect_layout", "list_sequences", "open_sequence"]


def _layouts() -> dict[str, tuple[Callable[[Path], bool], Callable[..., Sequence]]]:
    from bevfg.data import kitti_raw, nclt, oxford

    # Order matters: the first test that accepts a directory wins (sim before KITTI).
    return {
        "sim": (kitti.is_sim_dir, kitti.open_kitti),
        "kitti": (kitti.is_kitti_dir, kitti.open_kitti),
        "kitti_raw": (kitti_raw.is_kitti_raw_dir, kitti_raw.open_kitti_raw),
        "nclt": (nclt.is_nclt_dir, nclt.open_nclt),
        "oxford": (oxford.is_oxford_dir, oxford.open_oxford),
    }


LAYOUTS = ("sim", "kitti", "kitti_raw", "nclt", "oxford")


def detect_layout(path: str | Path) -> str | None:
    """Which reader a sequence directory needs ("sim", "kitti", "kitti_raw", "nclt", "oxford"), or None."""
    path = Path(path)
    if not path.is_dir():
        return None
    for name, (test, _) in _layouts().items():
        if test(path):
            return name
    return None


def open_sequence(path: str | Path, layout: str | None = None, **kw) -> Sequence:
    """Open one sequence directory, detecting its layout (or forcing ``layout``).

    A KITTI raw date directory holding one drive opens that drive, and so does a root of date
    directories holding one; one holding several is an error naming them. Keyword arguments go
    to the reader (``crop``, ``resize`` for all; see each reader).
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(path, "sequence directory")
    if not path.is_dir():
        raise InputFileError(path, "expected a sequence directory, got a file")
    layouts = _layouts()
    name = layout or detect_layout(path)
    if name is None and layout is None:
        from bevfg.data.kitti_raw import resolve_drive

        drive = resolve_drive(path)  # a date directory: its only drive, or an error naming them
        name, path = ("kitti_raw", drive) if drive is not None else (None, path)
    if name is None:
        found = sorted(p.name for p in path.iterdir())[:12]
        raise InputFileError(
            path,
            "not a recognised sequence directory. Expected one of: KITTI/sim (image_2/ or image_0/ with "
            "calib.txt or meta.yaml), KITTI raw (a drive with image_00..03/data/ or oxts/data/, or its date "
            "directory), NCLT (lb3/Cam1..5/), Oxford RobotCar (mono_rear/, mono_left/, "
            f"mono_right/ or stereo/centre/ with *.timestamps); found: {', '.join(found) or 'nothing'}",
        )
    if name not in layouts:
        raise ValueError(f"unknown layout {name!r}; choose from {', '.join(LAYOUTS)}")
    reader = layouts[name][1]
    allowed = [p for p in inspect.signature(reader).parameters if p != "path"]
    unknown = sorted(set(kw) - set(allowed))
    if unknown:
        raise ValueError(f"{name} reader has no option(s) {', '.join(unknown)}; it accepts {', '.join(allowed)}")
    return reader(path, **kw)


def list_sequences(root: str | Path, max_depth: int = 3) -> list[Path]:
    """All sequence directories under a dataset root (the root itself if it is one).

    Searches up to ``max_depth`` levels below ``root`` (e.g. ``OUT/sequences/*``, an NCLT
    root with one folder per date, an Oxford root with one folder per traversal) and does
    not descend into a sequence once found. Sorted by path.
    """
    root = Path(root)
    if not root.is_dir():
        raise MissingFileError(root, "dataset directory")
    found: list[Path] = []

    def walk(d: Path, depth: int) -> None:
        if detect_layout(d) is not None:
            found.append(d)
            return
        if depth >= max_depth:
            return
        try:
            children = sorted(c for c in d.iterdir() if c.is_dir() and not c.name.startswith("."))
        except PermissionError:
            return
        for c in children:
            walk(c, depth + 1)

    walk(root, 0)
    return found
