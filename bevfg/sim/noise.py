"""Procedural texture maths: integer hashes, tiled value noise and band-limited fBm.

All functions are vectorised over points and deterministic for a given seed. Noise is
*band-limited* by the pixel footprint (``fp``, metres per pixel at the hit point): an
octave whose wavelength is shorter than about two footprints fades out instead of
aliasing, which is a cheap analytic substitute for supersampling.
"""

from __future__ import annotations

import numpy as np

_TABLE = 512  # side of the value-noise lattice table (power of two)


def hash_u32(*ints: np.ndarray) -> np.ndarray:
    """Mix integer arrays (broadcast together) into well-spread uint32 values."""
    h = np.uint32(0x9E3779B9)
    with np.errstate(over="ignore"):
        for k, a in enumerate(ints):
            a = np.asarray(a).astype(np.int64).astype(np.uint32)
            h = h ^ (a * np.uint32((0x85EBCA6B + 0x27D4EB2F * k) & 0xFFFFFFFF))
            h = (h ^ (h >> np.uint32(15))) * np.uint32(0x2C1B3C6D)
            h = (h ^ (h >> np.uint32(12))) * np.uint32(0x297A2D39)
            h = h ^ (h >> np.uint32(15))
    return h


def hash_unit(*ints: np.ndarray) -> np.ndarray:
    """Hash integer arrays to floats in [0, 1) (float32)."""
    return (hash_u32(*ints) >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def ramp(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Linear step from 0 at ``e0`` to 1 at ``e1``, clamped (the argument of :func:`smoothstep`)."""
    return np.clip((x - e0) / (e1 - e0), 0.0, 1.0)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``e0`` to 1 at ``e1`` (e0 > e1 gives the falling step)."""
    t = ramp(e0, e1, x)
    return t * t * (3.0 - 2.0 * t)


def mod(a: np.ndarray, period: float) -> np.ndarray:
    """``np.mod(a, period)`` for a positive ``period``, bit for bit, ~4x faster on float32 ``a``.

    numpy computes a float32 ``fmodf`` per element (and adds ``period`` to negative remainders,
    rounding once). Here the remainder ``a - floor(a / p) p`` is computed in float64, where it
    is exact for |a| / p < 2**29 (p has 24 significant bits, the quotient at most 29), then
    corrected to [0, p) (the float64 quotient can round up to the next integer) and rounded to
    float32 once: the same value. Other dtypes, larger or non-finite values go to ``np.mod``.
    """
    a = np.asarray(a)
    if a.dtype != np.float32 or not period > 0:
        return np.mod(a, period)
    p = np.float64(np.float32(period))  # numpy would also compute with float32(period)
    if a.size and not np.abs(a).max() < p * 2**29:
        return np.mod(a, period)
    a64 = a.astype(np.float64)
    r = a64 / p
    np.floor(r, out=r)
    r *= p
    np.subtract(a64, r, out=r)
    np.add(r, p, out=r, where=r < 0)
    return r.astype(np.float32)


def soft_band(d: np.ndarray, half_width: float | np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Anti-aliased indicator of ``|d| < half_width`` with an edge one footprint ``fp`` wide."""
    return np.clip((half_width - np.abs(d)) / np.maximum(fp, 1e-4) + 0.5, 0.0, 1.0)


class NoiseBank:
    """Value noise on a random lattice table; each ``channel`` is a rotated, shifted copy.

    Several octaves at incommensurate scales and rotations hide the table's period
    (``512 * wavelength``), so textures do not visibly repeat.
    """

    def __init__(self, seed: int):
        rng = np.random.default_rng([seed, 0xB0A7])
        base = rng.random((_TABLE, _TABLE), dtype=np.float32)
        self.table = np.pad(base, ((0, 1), (0, 1)), mode="wrap").ravel()  # (513 * 513,)
        n = 64
        ang = rng.uniform(0, 2 * np.pi, n)
        self._rot = np.stack([np.cos(ang), np.sin(ang)], -1).astype(np.float32)
        self._off = rng.uniform(0, _TABLE, (n, 2)).astype(np.float32)

    def value(self, x: np.ndarray, y: np.ndarray, wavelength: float, channel: int = 0) -> np.ndarray:
        """Smooth value noise in [0, 1) at points (x, y) (metres), feature size ``wavelength`` metres."""
        c, s = self._rot[channel % len(self._rot)]
        ox, oy = self._off[channel % len(self._off)]
        f = np.float32(1.0 / wavelength)
        # u = (c x - s y) f + ox, v = (s x + c y) f + oy, computed in place (same float32 operations
        # in the same order as the plain expressions; fewer temporaries)
        u = c * x
        u -= s * y
        u *= f
        u += ox
        v = s * x
        v += c * y
        v *= f
        v += oy
        iu = np.floor(u)
        iv = np.floor(v)
        u -= iu  # fractional parts
        v -= iv
        fu = u * u * (3.0 - 2.0 * u)
        fv = v * v * (3.0 - 2.0 * v)
        # the table is padded by one row and column (copies of the first), so the four
        # corners of a cell are idx, idx + 1, idx + W, idx + W + 1 without wrapping
        # (the cell arithmetic in int32, converted once: the same indices while |u|, |v| < 2**31)
        m = _TABLE - 1
        idx32 = iv.astype(np.int32)
        idx32 &= m
        idx32 *= _TABLE + 1
        iu_i = iu.astype(np.int32)
        iu_i &= m
        idx32 += iu_i
        idx = idx32.astype(np.intp)
        t = self.table
        a = t.take(idx)
        idx += 1
        b = t.take(idx)
        idx += _TABLE
        cd = t.take(idx)
        idx += 1
        d = t.take(idx)
        # ab = a + (b - a) fu, cd = c + (d - c) fu, result ab + (cd - ab) fv
        b -= a
        b *= fu
        b += a
        d -= cd
        d *= fu
        d += cd
        d -= b
        d *= fv
        d += b
        return d

    def fbm(
        self,
        x: np.ndarray,
        y: np.ndarray,
        wavelength: float,
        octaves: int,
        fp: np.ndarray | None = None,
        channel: int = 0,
        gain: float = 0.55,
        lacunarity: float = 2.13,
    ) -> np.ndarray:
        """Fractal sum of ``octaves`` noise octaves, zero-mean, roughly in [-1, 1].

        Octave k has wavelength ``wavelength / lacunarity**k``; with a footprint ``fp``
        (metres per pixel, per point) octaves finer than ~2 footprints fade out.
        """
        out = np.zeros(np.shape(x), dtype=np.float32)
        # The normalisation covers every octave, faded or not, so a point's value never
        # depends on which other points are in the batch.
        norm = sum(gain**k for k in range(octaves))
        amp, lam = 1.0, wavelength
        n_pts = out.size
        fp_safe = None if fp is None or n_pts == 0 else np.maximum(fp, np.float32(1e-4))
        if fp_safe is not None:  # the extreme weight arguments lam / fp of the batch (division is monotonic)
            fp_lo, fp_hi = fp_safe.min(), fp_safe.max()
        for k in range(octaves):
            if fp_safe is None:
                out += np.float32(amp) * (self.value(x, y, lam, channel * 8 + k) - np.float32(0.5))
            elif ramp(1.5, 3.5, np.float32(lam) / fp_hi) >= 1:  # weight exactly 1 at every point
                out += np.float32(amp) * (self.value(x, y, lam, channel * 8 + k) - np.float32(0.5))
            elif ramp(1.5, 3.5, np.float32(lam) / fp_lo) <= 0:  # weight 0 everywhere, and for finer octaves
                break
            else:
                w = smoothstep(1.5, 3.5, np.float32(lam) / fp_safe)
                live = np.nonzero(w > 0)[0]
                if len(live) == 0:
                    break  # finer octaves fade out even sooner
                if len(live) < 0.7 * n_pts:  # evaluate only where the octave is resolved
                    v = self.value(x[live], y[live], lam, channel * 8 + k) - np.float32(0.5)
                    out[live] += np.float32(amp) * w[live] * v
                else:
                    out += np.float32(amp) * w * (self.value(x, y, lam, channel * 8 + k) - np.float32(0.5))
            amp *= gain
            lam /= lacunarity
        return out * np.float32(2.0 / max(norm, 1e-6))
