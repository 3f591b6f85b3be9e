"""KITTI raw OXTS (GPS/INS) packets and the devkit's timestamps: reading and poses.

- :func:`read_devkit_stamps`: a devkit ``timestamps.txt`` (``2011-09-26 13:02:25.964389445``
  per line, UTC wall clock) -> POSIX seconds.
- :func:`read_oxts_packets`: ``oxts/data/%010d.txt``, one packet per line of
  ``oxts/timestamps.txt`` (30 numbers each, in the order of :data:`OXTS_FIELDS`, which
  ``oxts/dataformat.txt`` lists).
- :func:`oxts_poses`: the devkit's ``convertOxtsToPose``: a Mercator projection scaled at the
  first latitude (``scale = cos(lat0)``, earth radius 6378137 m), ``R = Rz(yaw) Ry(pitch)
  Rx(roll)``, poses of the OXTS unit (x forward, y left, z up) re-based so the first is the
  identity.
- :func:`interpolate_poses`: poses at other times (geodesic interpolation on SE(3)).

Every failure names the file and, where there is one, the line.
"""

from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path

import numpy as np

from bevfg.data.files import require_increasing
from bevfg.errors import InputFileError, MissingFileError, require_file
from bevfg.geometry import euler_zyx, se3_exp, se3_inverse, se3_log

__all__ = [
    "EARTH_RADIUS_M",
    "OXTS_FIELDS",
    "check_dataformat",
    "interpolate_poses",
    "mercator",
    "oxts_poses",
    "read_devkit_stamps",
    "read_oxts_packets",
]

#: Field order of a KITTI raw OXTS packet (30 values per line, ``oxts/dataformat.txt``).
OXTS_FIELDS = (
    "lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl wu "
    "pos_accuracy vel_accuracy navstat numsats posmode velmode orimode"
).split()
#: Earth radius of the devkit's Mercator projection, metres.
EARTH_RADIUS_M = 6378137.0

_STAMP = re.compile(r"^(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})(?:\.(\d{1,9}))?$")


def read_devkit_stamps(path: Path, what: str) -> np.ndarray:
    """A devkit ``timestamps.txt`` -> (M,) POSIX seconds (UTC), strictly increasing.

    One ``YYYY-MM-DD hh:mm:ss[.fraction]`` per line (up to 9 fraction digits; float64 keeps
    them to ~0.2 us). Blank lines only at the end. Raises InputFileError naming the file and
    the line of the first malformed or non-increasing stamp.
    """
    path = require_file(path, what)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise InputFileError(path, f"no {what}")
    t = np.empty(len(lines))
    for k, line in enumerate(lines):
        m = _STAMP.match(line.strip())
        if m is None:
            raise InputFileError(
                path, f"cannot parse timestamp {line.strip()!r} (expected 'YYYY-MM-DD hh:mm:ss.fffffffff')", k + 1
            )
        try:
            whole = _dt.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").replace(tzinfo=_dt.timezone.utc)
        except ValueError as e:
            raise InputFileError(path, f"invalid timestamp {line.strip()!r}: {e}", k + 1) from None
        t[k] = whole.timestamp() + (float("0." + m.group(2)) if m.group(2) else 0.0)
    require_increasing(path, t, np.arange(1, len(t) + 1), what)
    return t


def check_dataformat(path: Path) -> None:
    """Check ``oxts/dataformat.txt`` lists :data:`OXTS_FIELDS` in order (InputFileError naming the line).

    The devkit's file names the z acceleration ``ay`` a second time; that is accepted.
    """
    names = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        if line.strip():
            names.append((line.partition(":")[0].strip(), lineno))
    if len(names) != len(OXTS_FIELDS):
        raise InputFileError(path, f"lists {len(names)} fields, the reader expects {len(OXTS_FIELDS)}")
    for k, ((name, lineno), want) in enumerate(zip(names, OXTS_FIELDS, strict=True)):
        if name != want and not (want == "az" and name == "ay"):
            raise InputFileError(path, f"field {k + 1} is {name!r}, the reader expects {want!r}", lineno)


def read_oxts_packets(folder: Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Read an ``oxts`` folder -> (columns by :data:`OXTS_FIELDS` name, each (M,); stamps (M,) POSIX s).

    Packet k is ``data/%010d.txt`` for line k + 1 of ``timestamps.txt``: a missing packet
    is a MissingFileError naming it, a packet without 30 numbers an InputFileError naming it
    and its line, a packet with no timestamp an InputFileError naming ``timestamps.txt``.
    """
    folder = Path(folder)
    stamps = read_devkit_stamps(folder / "timestamps.txt", "OXTS timestamps")
    data_dir = folder / "data"
    if not data_dir.is_dir():
        raise MissingFileError(data_dir, "OXTS packet folder")
    if (data_dir / "dataformat.txt").is_file():
        check_dataformat(data_dir / "dataformat.txt")
    elif (folder / "dataformat.txt").is_file():
        check_dataformat(folder / "dataformat.txt")
    n_files = sum(1 for p in data_dir.glob("*.txt") if p.name != "dataformat.txt")
    if n_files > len(stamps):
        raise InputFileError(folder / "timestamps.txt", f"{len(stamps)} timestamps for {n_files} packets in {data_dir}")
    rows = np.empty((len(stamps), len(OXTS_FIELDS)))
    for k in range(len(stamps)):
        rows[k] = _read_packet(data_dir / f"{k:010d}.txt", k + 1, folder / "timestamps.txt")
    return {name: rows[:, j] for j, name in enumerate(OXTS_FIELDS)}, stamps


def _read_packet(path: Path, stamp_line: int, stamps_file: Path) -> np.ndarray:
    if not path.is_file():
        raise MissingFileError(path, f"OXTS packet (for line {stamp_line} of {stamps_file})")
    lines = [(n, ln) for n, ln in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1)]
    lines = [(n, ln) for n, ln in lines if ln.strip()]
    if len(lines) != 1:
        raise InputFileError(path, f"expected one line of {len(OXTS_FIELDS)} numbers, found {len(lines)} lines")
    lineno, text = lines[0]
    fields = text.split()
    if len(fields) != len(OXTS_FIELDS):
        found = f"expected {len(OXTS_FIELDS)} numbers in an OXTS packet, found {len(fields)}"
        raise InputFileError(path, found, lineno)
    try:
        values = np.array([float(v) for v in fields])
    except ValueError:
        raise InputFileError(path, "non-numeric value in an OXTS packet", lineno) from None
    if not np.all(np.isfinite(values[:23])):
        raise InputFileError(path, "non-finite pose, velocity or rate in an OXTS packet", lineno)
    return values


def mercator(lat: np.ndarray, lon: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The devkit's ``latlonToMercator``: degrees -> (x east, y north) metres, (M,) each.

    ``x = scale * lon * pi * er / 180``, ``y = scale * er * log(tan((90 + lat) * pi / 360))``.
    """
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    x = scale * lon * np.pi * EARTH_RADIUS_M / 180.0
    y = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
    return x, y


def oxts_poses(cols: dict[str, np.ndarray]) -> np.ndarray:
    """OXTS unit poses (M, 4, 4) from lat, lon, alt, roll, pitch, yaw; the first is the identity.

    The world is the first packet's OXTS frame (x forward, y left, z up); before the re-basing
    it is the Mercator plane (x east, y north, z up: altitude), scaled at the first latitude.
    """
    lat = np.asarray(cols["lat"], dtype=np.float64)
    scale = float(np.cos(np.deg2rad(lat[0])))
    x, y = mercator(lat, cols["lon"], scale)
    T = np.zeros((len(lat), 4, 4))
    T[:, :3, :3] = euler_zyx(cols["roll"], cols["pitch"], cols["yaw"])
    T[:, :3, 3] = np.stack([x, y, np.asarray(cols["alt"], dtype=np.float64)], axis=1)
    T[:, 3, 3] = 1.0
    out = se3_inverse(T[0]) @ T
    out[0] = np.eye(4)
    return out


def interpolate_poses(
    t_ref: np.ndarray, T_ref: np.ndarray, t: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at times ``t`` (N,) from poses ``T_ref`` (M, 4, 4) at sorted times ``t_ref`` (M,), M >= 2.

    ``T(t) = T_k exp(s log(T_k^-1 T_k+1))`` with ``s = (t - t_k) / (t_k+1 - t_k)``; within
    ``tolerance`` seconds outside ``[t_ref[0], t_ref[-1]]`` the end interval is extended.
    Returns (poses (N, 4, 4), NaN where invalid; valid (N,) bool).
    """
    t_ref = np.asarray(t_ref, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if len(t_ref) < 2:
        raise ValueError("need at least two reference poses to interpolate")
    k = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 2)
    s = (t - t_ref[k]) / (t_ref[k + 1] - t_ref[k])
    valid = (t >= t_ref[0] - tolerance) & (t <= t_ref[-1] + tolerance)
    delta = se3_log(se3_inverse(T_ref[k]) @ T_ref[k + 1])
    out = T_ref[k] @ se3_exp(s[:, None] * delta)
    out[~valid] = np.nan
    return out, valid
