"""Wheel (vehicle speed) and IMU logs as CSV with a header (the format the simulator writes).

The columns and units, in one place (docs/graph.md, "Sensor logs", says the same)::

    wheel.csv   t        s, the camera clock, strictly increasing        required
                v        m/s, forward speed of the body origin           required, or v_left + v_right
                v_left   m/s, left wheel speed                           optional (v_right with it)
                v_right  m/s, right wheel speed                          optional (v_left with it)
                omega    rad/s, yaw rate, positive = left turn            optional: without it the log is
                                                                          speed only (yaw from the gyro)
                v_lat    m/s, lateral speed, positive = left (an INS)     optional (default: no slip)
    imu.csv     t        s                                                required
                gyro_z   rad/s about body z (up)                          required
                gyro_x   rad/s about body x (forward)                     optional, with gyro_y
                gyro_y   rad/s about body y (left)                        optional, with gyro_x

For example::

    t,v_left,v_right,v,omega
    0.00,5.01,4.99,5.00,-0.004
    t,v                     # a CAN speed log: speed only
    t,v_left,v_right        # per-wheel speeds without a yaw rate: v = their mean, speed only

``v_left``/``v_right`` may be empty (``nan``) when ``v`` is given; every other column given
must be finite on every row (a NaN names its line). Extra columns are allowed and ignored
(e.g. accelerometer axes). Gaps are not checked here: the graph's integration refuses an
interval with a gap longer than ``max_gap`` and the frame is bridged and reported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, require_file
from bevfg.io._text import is_number
from bevfg.io.atomic import atomic_write_text
from bevfg.types import ImuLog, WheelLog

WHEEL_COLUMNS = ("t", "v_left", "v_right", "v", "omega", "v_lat")
IMU_COLUMNS = ("t", "gyro_z")
IMU_XY_COLUMNS = ("gyro_x", "gyro_y")


def _header(path: Path) -> list[str]:
    with open(path, encoding="utf-8", errors="replace") as f:
        return [h.strip() for h in f.readline().strip().split(",")]


def _read_csv(path: str | Path, required: tuple[str, ...], what: str) -> dict[str, np.ndarray]:
    """Columns of a sensor CSV; every ``required`` column must be present and finite on every row."""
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
        if len(bad):
            raise InputFileError(path, f"non-finite {name}", int(lines[bad[0]]))
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise InputFileError(path, "timestamps are not strictly increasing", int(lines[bad[0] + 1]))
    return cols


def read_wheel_csv(path: str | Path) -> WheelLog:
    """Read ``wheel.csv``: t and v (or v_left and v_right) required; omega, v_lat optional.

    Without ``omega`` the log is speed only (``WheelLog.omega`` None); without ``v`` the
    forward speed is the mean of ``v_left`` and ``v_right``.
    """
    p = require_file(path, "wheel odometry CSV")
    header = _header(p)
    lr = [c for c in ("v_left", "v_right") if c in header]
    if len(lr) == 1:
        other = "v_right" if lr[0] == "v_left" else "v_left"
        raise InputFileError(p, f"header has {lr[0]} but not {other} (give both or neither)", 1)
    if "t" not in header or ("v" not in header and not lr):
        lacks = ", ".join(c for c in ("t", "v") if c not in header)
        raise InputFileError(
            p, f"header lacks column(s) {lacks} (needs t and v, or t, v_left and v_right; has: {', '.join(header)})", 1
        )
    required = ("t",) + (("v",) if "v" in header else ("v_left", "v_right"))
    required += tuple(c for c in ("omega", "v_lat") if c in header)
    c = _read_csv(p, required, "wheel odometry")
    v = c["v"] if "v" in header else 0.5 * (c["v_left"] + c["v_right"])
    return WheelLog(c["t"], v, c.get("omega"), c.get("v_left"), c.get("v_right"), c.get("v_lat"))


def read_imu_csv(path: str | Path) -> ImuLog:
    """Read ``imu.csv`` (columns t, gyro_z required; gyro_x, gyro_y optional, both or neither)."""
    header = _header(require_file(path, "IMU CSV"))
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
    """Write ``wheel.csv``: t,v_left,v_right,v[,omega][,v_lat] (omega left out of a speed-only log; atomic)."""
    nan = np.full(len(log.t), np.nan)
    cols = {
        "t": log.t,
        "v_left": nan if log.v_left is None else log.v_left,
        "v_right": nan if log.v_right is None else log.v_right,
        "v": log.v,
    }
    if log.omega is not None:
        cols["omega"] = log.omega
    if log.v_lat is not None:
        cols["v_lat"] = log.v_lat
    return _write_csv(path, cols)


def write_imu_csv(path: str | Path, log: ImuLog) -> Path:
    """Write ``imu.csv`` with the header t,gyro_z (plus gyro_x,gyro_y for a three-axis log; atomic)."""
    cols = {"t": log.t, "gyro_z": log.gyro_z}
    if log.three_axis:
        cols.update(gyro_x=log.gyro_x, gyro_y=log.gyro_y)
    return _write_csv(path, cols)
