"""Shared parsing of whitespace-separated numeric text files with file:line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, require_file


def read_numeric_rows(
    path: str | Path,
    ncols: int | tuple[int, ...],
    what: str,
    comment: str = "#",
    delimiter: str | None = None,
) -> list[tuple[int, np.ndarray]]:
    """Parse every non-empty, non-comment line into floats.

    Args:
        path: file to read.
        ncols: the allowed number(s) of values per line.
        what: a short name of the format, used in error messages.
        delimiter: None splits on whitespace; "," for CSV.
    Returns:
        list of (1-based line number, (ncols,) float64 values).
    """
    path = require_file(path, f"{what} file")
    allowed = (ncols,) if isinstance(ncols, int) else tuple(ncols)
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith(comment):
                continue
            fields = text.split(delimiter) if delimiter else text.split()
            if len(fields) not in allowed:
                expected = " or ".join(str(n) for n in allowed)
                raise InputFileError(path, f"expected {expected} numbers in a {what} line, found {len(fields)}", lineno)
            try:
                values = np.array([float(v) for v in fields], dtype=np.float64)
            except ValueError:
                bad = next(v for v in fields if not is_number(v))
                raise InputFileError(path, f"non-numeric value {bad!r} in a {what} line", lineno) from None
            if not np.all(np.isfinite(values)):
                raise InputFileError(path, f"non-finite value in a {what} line", lineno)
            rows.append((lineno, values))
    return rows


def is_number(text: str) -> bool:
    """Whether ``text`` parses as a float (for naming the bad field of a numeric line)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def format_row(values: np.ndarray) -> str:
    """Numbers in full precision (round-trips float64 exactly), space separated."""
    return " ".join(repr(float(v)) for v in values)
