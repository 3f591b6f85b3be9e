"""Progress output: a tqdm bar on a terminal, periodic plain lines in a pipe or a log file.

A bar redraws itself with carriage returns, which a log file keeps as one long line (or, split
on them, hundreds). When stderr is not a terminal, :func:`progress_bar` returns a :class:`LineProgress`
instead: one line ``DESC: N/TOTAL UNIT (P%), R UNIT/s, T s`` every ``interval_s`` seconds and
one when it closes. Both take the same calls (iterate, ``update``, ``set_postfix``, ``close``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any

#: Seconds between the plain progress lines.
LINE_INTERVAL_S = 10.0


class LineProgress:
    """tqdm's interface (the part bevfg uses) as plain lines on ``file``, at most one per ``interval_s``."""

    def __init__(
        self,
        iterable: Iterable | None = None,
        *,
        total: int | None = None,
        desc: str = "",
        unit: str = "it",
        initial: int = 0,
        disable: bool = False,
        file=None,
        interval_s: float = LINE_INTERVAL_S,
        clock=time.monotonic,
    ):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.total, self.desc, self.unit, self.n, self.initial = total, desc, unit, initial, initial
        self.disable, self.file, self.interval_s, self._clock = disable, file, interval_s, clock
        self._t0 = self._last = clock()
        self._postfix = ""
        self._closed = False

    def __iter__(self) -> Iterator:
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = self._clock()
        if now - self._last >= self.interval_s:
            self._last = now
            self._print(now)

    def set_postfix(self, **kw: Any) -> None:
        self._postfix = ", ".join(f"{k}={v}" for k, v in kw.items())

    def set_postfix_str(self, s: str) -> None:
        self._postfix = s

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.n > self.initial:
                self._print(self._clock(), done=True)

    def line(self, now: float, done: bool = False) -> str:
        """The progress line at time ``now``."""
        dt = max(now - self._t0, 1e-9)
        count = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        pct = f" ({100.0 * self.n / self.total:.0f}%)" if self.total else ""
        text = f"{self.desc}: {'done ' if done else ''}{count} {self.unit}{pct}, "
        text += f"{(self.n - self.initial) / dt:.2f} {self.unit}/s, {dt:.0f} s"
        return text + (f", {self._postfix}" if self._postfix else "")

    def _print(self, now: float, done: bool = False) -> None:
        if not self.disable:
            print(self.line(now, done), file=self.file or sys.stderr, flush=True)


def progress_bar(iterable: Iterable | None = None, **kw: Any):
    """A tqdm bar when stderr is a terminal, else a :class:`LineProgress` (same arguments: ``total``,
    ``desc``, ``unit``, ``initial``, ``disable``; tqdm-only ones such as ``leave`` are passed to tqdm)."""
    stream = kw.get("file") or sys.stderr
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(iterable, **kw)
    kw.pop("leave", None)
    return LineProgress(iterable, **kw)
