"""What the readers share for the files datasets ship: where to look, image lists, numeric
tables, increasing timestamps, and the remarks a reader records on its sequence.

Every failure names the file (and the line, where there is one): ``MissingFileError`` for a
file or folder that is not there, ``InputFileError`` for one that cannot be used.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from bevfg.data.base import read_image_rgb
from bevfg.errors import InputFileError, MissingFileError, require_file
from bevfg.io._text import is_number

__all__ = [
    "find_first",
    "note",
    "png_size",
    "read_csv_table",
    "require_images",
    "require_increasing",
    "search_roots",
]


def note(seq_notes: list[str], message: str, warn: bool = True, stacklevel: int = 3) -> None:
    """Record a reader remark (and emit it as a UserWarning when ``warn``).

    ``stacklevel`` is that of :func:`warnings.warn` counted from here: 3 attributes the
    warning to the caller of the reader that calls this, 4 when a helper of the reader does.
    """
    seq_notes.append(message)
    if warn:
        warnings.warn(message, UserWarning, stacklevel=stacklevel)


def require_images(folder: Path, pattern: str, what: str) -> list[Path]:
    """Sorted image files in ``folder`` matching ``pattern``; MissingFileError when none."""
    if not folder.is_dir():
        raise MissingFileError(folder, f"{what} folder")
    files = sorted(folder.glob(pattern))
    if not files:
        raise MissingFileError(folder / pattern, f"{what} images")
    return files


def find_first(candidates: list[Path]) -> Path | None:
    """The first existing path of a list (None if none exists)."""
    return next((p for p in candidates if p.exists()), None)


def search_roots(root: Path) -> list[Path]:
    """``root``, its parent and grandparent: where a sequence's side folders are looked for
    (NCLT's ``sensor_data/``, ``cam_params/``, the RobotCar SDK's ``models/``, ...)."""
    return [root, root.parent, root.parent.parent]


def require_increasing(path: Path, t: np.ndarray, lines: np.ndarray, what: str = "timestamps") -> None:
    """Raise InputFileError naming ``path`` and the line of the first ``t[k] <= t[k - 1]``.

    Args:
        t: (M,) times read from ``path``.
        lines: (M,) 1-based line number of each time in ``path``.
        what: the column's name in the message.
    """
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise InputFileError(path, f"{what} are not strictly increasing", int(lines[bad[0] + 1]))


def read_csv_table(
    path: Path, ncols: int | None, what: str, header: bool = False, min_cols: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Numeric CSV rows -> (rows (M, C) float64, 1-based line numbers (M,)).

    ``ncols`` fixes the column count (None: take the first row's, at least ``min_cols``).
    NaN fields are allowed (callers decide); other non-numeric fields raise InputFileError
    naming the file and line.
    """
    path = require_file(path, what)
    rows, lines = [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#") or (header and lineno == 1):
                continue
            fields = text.split(",")
            if ncols is None:
                ncols = len(fields)
                if min_cols is not None and ncols < min_cols:
                    raise InputFileError(path, f"expected at least {min_cols} columns in {what}, found {ncols}", lineno)
            if len(fields) != ncols:
                raise InputFileError(path, f"expected {ncols} values in a {what} line, found {len(fields)}", lineno)
            try:
                rows.append([float(v) for v in fields])
            except ValueError:
                bad = next(v for v in fields if not is_number(v))
                raise InputFileError(path, f"non-numeric value {bad.strip()!r} in a {what} line", lineno) from None
            lines.append(lineno)
    if not rows:
        raise InputFileError(path, f"no rows in {what}")
    return np.array(rows, dtype=np.float64), np.array(lines, dtype=np.int64)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG from its header (no decoding); falls back to decoding."""
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    img = read_image_rgb(path)
    return img.shape[1], img.shape[0]
