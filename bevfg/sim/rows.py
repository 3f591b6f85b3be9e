"""Speed helpers for the shading: row-wise array products and puts, and glibc heap tuning.

Each row helper gives the same values as the numpy broadcast or fancy-index expression in
its docstring, several times faster (numpy runs an (M, 3) broadcast as M loops of length 3,
and row-wise fancy assignment record by record).
"""

from __future__ import annotations

import ctypes
import sys

import numpy as np


def outer(g: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """``g[:, None] * rgb`` for g (M,) and a colour rgb (3,) -> (M, 3), computed channel by channel.

    Same values as the broadcast, which numpy runs as M loops of length 3 (~6x slower).
    """
    rgb = np.asarray(rgb)
    out = np.empty((len(g), 3), dtype=np.result_type(g, rgb))
    for c in range(3):
        np.multiply(g, rgb[c], out=out[:, c])
    return out


def scale_rows(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``a * g[:, None]`` for a (M, 3) and g (M,) -> (M, 3), channel by channel (same values, faster)."""
    out = np.empty(a.shape, dtype=np.result_type(a, g))
    for c in range(3):
        np.multiply(a[:, c], g, out=out[:, c])
    return out


def blend_rows(a: np.ndarray, w: np.ndarray, b) -> np.ndarray:
    """``a * (1 - w[:, None]) + w[:, None] * b`` for a (M, 3), w (M,) and b (M, 3), (3,) or a scalar,
    channel by channel (same values, faster)."""
    b = np.broadcast_to(b, a.shape)
    out = np.empty(a.shape, dtype=np.result_type(a, w, b))
    keep = 1 - w
    for c in range(3):
        out[:, c] = a[:, c] * keep + w * b[:, c]
    return out


def put_rows(dst: np.ndarray, idx: np.ndarray, src: np.ndarray) -> None:
    """``dst[idx] = src`` for a C-contiguous dst (N, C) and src (M, C) of its dtype, idx (M,) integers.

    One 1-D ``put`` of C-element records: numpy's row-wise fancy assignment is ~4x slower.
    (Row gathers likewise go through ``take(idx, axis=0)``, ~5x faster than ``a[idx]``.)
    """
    rec = np.dtype((np.void, dst.strides[0]))
    src = np.ascontiguousarray(src, dtype=dst.dtype)
    np.put(dst.view(rec).reshape(-1), idx, src.view(rec).reshape(-1))


_M_TOP_PAD = -2  # glibc mallopt parameter
_malloc_tuned = False


def tune_malloc() -> None:
    """Let glibc keep 64 MiB of freed heap for reuse instead of handing it back to the OS.

    Shading allocates many short-lived arrays of 0.1-1.5 MB per frame. With glibc's defaults
    each of them comes from fresh pages (the heap is trimmed after the frees, or the block is
    mmapped), and the page faults cost more than the arithmetic: value noise on 128k points
    took ~3x longer than with the padding. Process-wide and harmless elsewhere (the process
    keeps up to 64 MiB more per malloc arena); a no-op where glibc's ``mallopt`` is missing.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    if not sys.platform.startswith("linux"):
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt(_M_TOP_PAD, 64 << 20)
