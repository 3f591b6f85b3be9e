"""Shared parsing of whitespace-separated numeric text files with file:line errors."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import NamedTuple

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
            text = line.split(comment, 1)[0].strip()
            if not text:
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


class NumericTable(NamedTuple):
    """The values of a numeric text file and where each row came from.

    Attributes:
        path: the file.
        values: (N, C) float64, one row per data line.
        comment: the comment marker of the file.
    """

    path: Path
    values: np.ndarray
    comment: str

    def lineno(self, k: int) -> int:
        """1-based line number of data row ``k`` (the file is read again: for error messages)."""
        with open(self.path, encoding="utf-8", errors="replace") as f:
            data = (i for i, line in enumerate(f) if line.split(self.comment, 1)[0].strip())
            return next(i for n, i in enumerate(data) if n == k) + 1


def read_numeric_table(path: str | Path, ncols: int | tuple[int, ...], what: str, comment: str = "#") -> NumericTable:
    """Parse a whitespace-separated numeric file in one pass, the checks vectorised -> (N, C).

    Every line that is not empty once a ``comment`` and what follows it is removed must hold
    the same number of values, one of ``ncols``. The file is read once and converted by
    numpy's C parser (the line numbers are found only for an error message); only when that
    fails is it read line by line
    (:func:`read_numeric_rows`) to name the offending line.

    Raises:
        InputFileError: a line with another number of values, a non-numeric or non-finite
            value, naming the file and line.
    """
    path = require_file(path, f"{what} file")
    allowed = (ncols,) if isinstance(ncols, int) else tuple(ncols)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": checked below
            values = np.loadtxt(path, dtype=np.float64, comments=comment, ndmin=2, encoding="utf-8")
    except ValueError:  # also UnicodeDecodeError
        values = None
    if values is None or (values.size and values.shape[1] not in allowed):
        # Slow path, for the message: the line and what is wrong with it.
        rows = read_numeric_rows(path, ncols, what, comment)
        counts = sorted({len(v) for _, v in rows})
        if len(counts) > 1:
            lineno = next(n for n, v in rows if len(v) != len(rows[0][1]))
            msg = f"lines hold different numbers of values ({' and '.join(map(str, counts))}) in a {what} file"
            raise InputFileError(path, msg, lineno)
        values = np.array([v for _, v in rows]).reshape(len(rows), -1)  # numbers numpy's parser refused
    if values.size == 0:
        values = np.zeros((0, allowed[0]))
    table = NumericTable(path, values, comment)
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        raise InputFileError(path, f"non-finite value in a {what} line", table.lineno(int(np.argmin(finite))))
    return table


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
