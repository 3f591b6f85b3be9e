"""Errors a user can act on: each names the file (and line) and what was wrong."""

from __future__ import annotations

from pathlib import Path


class BevfgError(Exception):
    """Base class of every error bevfg raises on purpose (the CLI prints these plainly)."""


class InputFileError(BevfgError, ValueError):
    """A file exists but its content is wrong. Names the file and, if known, the line."""

    def __init__(self, path: str | Path, message: str, line: int | None = None):
        self.path = Path(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else str(self.path)
        super().__init__(f"{where}: {message}")


class MissingFileError(BevfgError, FileNotFoundError):
    """A file or directory that was expected is not there."""

    def __init__(self, path: str | Path, what: str = "file"):
        self.path = Path(path)
        super().__init__(f"{self.path}: {what} not found")


class ConfigError(BevfgError, ValueError):
    """A configuration value or key is wrong (unknown key, wrong type, bad override)."""


def require_file(path: str | Path, what: str = "file") -> Path:
    """Return ``Path(path)`` if it is an existing file, else raise MissingFileError."""
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(p, what)
    return p


def require_dir(path: str | Path, what: str = "directory") -> Path:
    """Return ``Path(path)`` if it is an existing directory, else raise MissingFileError."""
    p = Path(path)
    if not p.is_dir():
        raise MissingFileError(p, what)
    return p
