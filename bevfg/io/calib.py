"""KITTI odometry ``calib.txt``: projection matrices P0..P3 and the velodyne ``Tr``.

Two forms are read:

- labelled, as KITTI ships it: ``P0: 12 numbers`` … ``Tr: 12 numbers``;
- unlabelled: 12 numbers per line, taken in the order P0, P1, P2, P3, Tr (the form of
  ``../shared/data/kitti06_snippet/calib.txt``, which holds P0 and P1 only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.errors import InputFileError, require_file
from bevfg.io._text import format_row
from bevfg.io.atomic import atomic_write_text

_ORDER = ("P0", "P1", "P2", "P3", "Tr")


@dataclass(frozen=True)
class KittiCalib:
    """Calibration of one KITTI odometry sequence.

    Attributes:
        P: name -> (3, 4) projection matrix of the rectified camera ("P0" … "P3").
        Tr: (4, 4) velodyne-to-camera-0 transform, or None.
    """

    P: dict[str, np.ndarray]
    Tr: np.ndarray | None = None

    def intrinsics(self, camera: str = "P0") -> np.ndarray:
        """(3, 3) intrinsics K of a rectified camera (left 3x3 block of its P)."""
        if camera not in self.P:
            raise KeyError(f"calibration has no {camera}; it has {sorted(self.P)}")
        return self.P[camera][:, :3].copy()

    def baseline(self, camera: str = "P1") -> float:
        """Offset (m) of a rectified camera from camera 0 along x: -P[0,3] / fx."""
        P = self.P[camera]
        return float(-P[0, 3] / P[0, 0])


def read_kitti_calib(path: str | Path) -> KittiCalib:
    """Read a labelled or unlabelled KITTI ``calib.txt``."""
    path = require_file(path, "KITTI calib.txt")
    entries: dict[str, np.ndarray] = {}
    labelled: bool | None = None
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            name = None
            head, sep, rest = text.partition(":")
            if sep:
                name, text = head.strip(), rest
            if labelled is None:
                labelled = name is not None
            elif labelled != (name is not None):
                raise InputFileError(path, "mixes labelled and unlabelled lines", lineno)
            fields = text.split()
            if len(fields) != 12:
                raise InputFileError(path, f"expected 12 numbers in a calibration line, found {len(fields)}", lineno)
            try:
                values = np.array([float(v) for v in fields]).reshape(3, 4)
            except ValueError:
                raise InputFileError(path, "non-numeric value in a calibration line", lineno) from None
            if name is None:
                if len(entries) >= len(_ORDER):
                    raise InputFileError(path, f"more than {len(_ORDER)} unlabelled lines", lineno)
                name = _ORDER[len(entries)]
            if name in entries:
                raise InputFileError(path, f"{name} appears twice", lineno)
            entries[name] = values
    P = {k: v for k, v in entries.items() if k.startswith("P")}
    if "P0" not in P:
        raise InputFileError(path, "no P0 projection matrix")
    for name, Pk in P.items():
        if Pk[0, 0] <= 0 or Pk[1, 1] <= 0 or Pk[2, 2] != 1.0:
            raise InputFileError(path, f"{name} is not a rectified projection matrix (fx, fy > 0, P[2,2] = 1)")
    Tr = None
    if "Tr" in entries:
        Tr = np.eye(4)
        Tr[:3, :] = entries["Tr"]
    return KittiCalib(P=P, Tr=Tr)


def write_kitti_calib(path: str | Path, calib: KittiCalib) -> Path:
    """Write a labelled ``calib.txt`` (atomic)."""
    lines = [f"{name}: {format_row(calib.P[name].reshape(-1))}\n" for name in sorted(calib.P)]
    if calib.Tr is not None:
        lines.append(f"Tr: {format_row(calib.Tr[:3, :].reshape(-1))}\n")
    return atomic_write_text(path, "".join(lines))
