"""Wheel and IMU logs as CSV with a header (the format the simulator writes).

``wheel.csv``::

    t,v_left,v_right,v,omega
    0.00,5.01,4.99,5.00,-0.004        # s, m/s, m/s, m/s, rad/s

``v_left``/``v_right`` may be empty (``nan``) when a source only gives ``v, omega``.

``imu.csv``::

    t,gyro_z[,gyro_x,gyro_y]
    0.00,0.0012                        # s, rad/s (about body z, up)

``gyro_x``/``gyro_y`` (rad/s about body x forward, y left) are optional, both or neither; the
simulator writes them, and a network lifted at the body's attitude needs them.

Extra columns are kept out of the typed log but allowed (e.g. accelerometer axes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, require_file
from bevfg.io._text import is_number
from bevfg.io.atomic import atomic_write_text
from bevfg.types import ImuLog, WheelLog

WHEEL_COLUMNS = ("t", "v_left", "v_right", "v", "omega")
IMU_COLUMNS = ("t", "gyro_z")
IMU_XY_COLUMNS = ("gyro_x", "gyro_y")


def _read_csv(path: str | Path, required: tuple[str, ...], what: str) -> dict[str, np.ndarray]:
    path = require_file(path, f"{what} CSV")
    with open(path, encoding="utf-8", errors="replace") as f:
        header_line = f.readline()
        header = [h.strip() for h in header_line.strip().split(",")]
        missing = [c for c in required if c not in header]
        if missing:
            raise InputFileError(path, f"header lacks column(s) {', '.join(missing)} (has: {', '.join(header)})", 1)
        rows = []
        for lineno, line in enumerate(f, start=2):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.split(",")
            if len(fields) != len(header):
                raise InputFileError(path, f"expected {len(header)} values, found {len(fields)}", lineno)
            try:
                rows.append([float(v) if v.strip() else np.nan for v in fields])
            except ValueError:
                bad = next(v for v in fields if v.strip() and not is_number(v))
                raise InputFileError(path, f"non-numeric value {bad.strip()!r}", lineno) from None
            rows[-1].append(lineno)
    if not rows:
        raise InputFileError(path, f"no {what} samples")
    data = np.array(rows, dtype=np.float64)
    lines = data[:, -1].astype(int)
    cols = {name: data[:, k] for k, name in enumerate(header)}
    t = cols["t"]
    for name in required:
        bad = np.nonzero(~np.isfinite(cols[name]))[0]
        if len(bad) and name in ("t", "v", "omega", "gyro_z", "gyro_x", "gyro_y"):
            raise InputFileError(path, f"non-finite {name}", int(lines[bad[0]]))
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", int(lines[bad[0] + 1]))
    return cols


def read_wheel_csv(path: str | Path) -> WheelLog:
    """Read ``wheel.csv`` (columns t, v, omega required; v_left, v_right optional)."""
    c = _read_csv(path, ("t", "v", "omega"), "wheel odometry")
    return WheelLog(c["t"], c["v"], c["omega"], c.get("v_left"), c.get("v_right"))


def read_imu_csv(path: str | Path) -> ImuLog:
    """Read ``imu.csv`` (columns t, gyro_z required; gyro_x, gyro_y optional, both or neither)."""
    with open(require_file(path, "IMU CSV"), encoding="utf-8", errors="replace") as f:
        header = [h.strip() for h in f.readline().strip().split(",")]
    xy = [c for c in IMU_XY_COLUMNS if c in header]
    if len(xy) == 1:
        other = IMU_XY_COLUMNS[1 - IMU_XY_COLUMNS.index(xy[0])]
        raise InputFileError(path, f"header has {xy[0]} but not {other} (give both or neither)", 1)
    c = _read_csv(path, IMU_COLUMNS + tuple(xy), "IMU")
    return ImuLog(c["t"], c["gyro_z"], c.get("gyro_x"), c.get("gyro_y"))


def _write_csv(path: str | Path, columns: dict[str, np.ndarray]) -> Path:
    names = list(columns)
    arr = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    lines = [",".join(names)]
    lines += [",".join("" if np.isnan(v) else repr(float(v)) for v in row) for row in arr]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def write_wheel_csv(path: str | Path, log: WheelLog) -> Path:
    """Write ``wheel.csv`` with the header t,v_left,v_right,v,omega (atomic)."""
    nan = np.full(len(log.t), np.nan)
    return _write_csv(
        path,
        {
            "t": log.t,
            "v_left": nan if log.v_left is None else log.v_left,
            "v_right": nan if log.v_right is None else log.v_right,
            "v": log.v,
            "omega": log.omega,
        },
    )


def write_imu_csv(path: str | Path, log: ImuLog) -> Path:
    """Write ``imu.csv`` with the header t,gyro_z (plus gyro_x,gyro_y for a three-axis log; atomic)."""
    cols = {"t": log.t, "gyro_z": log.gyro_z}
    if log.three_axis:
        cols.update(gyro_x=log.gyro_x, gyro_y=log.gyro_y)
    return _write_csv(path, cols)
