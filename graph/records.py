"""What the smoother did with each measurement: counters, warnings and edge records.

Warnings go to the logger ``graph.smoother`` (unless :attr:`Ledger.log` is False) as well
as to :attr:`Ledger.events`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

__all__ = ["EdgeRecord", "Ledger", "Rejection", "SmootherStats"]

log = logging.getLogger("graph.smoother")


@dataclass
class SmootherStats:
    """Counts of what the smoother did with its input (all ints)."""

    frames: int = 0
    visual_edges: int = 0  # visual factors added
    wheel_factors: int = 0
    gyro_factors: int = 0
    rejected_nonfinite: int = 0  # NaN/inf in a T_ij, covariance or increment
    rejected_not_ok: int = 0  # RelativePose.ok is False
    rejected_bad_pose: int = 0  # T_ij is not an SE(2) matrix
    rejected_bad_cov: int = 0  # covariance not symmetric positive definite
    rejected_index: int = 0  # edge not ending at the new frame, or i >= j
    rejected_outside_window: int = 0  # edge to a frame not (or no longer) in the window
    dropped_over_k: int = 0  # valid edges beyond the K most recent
    ignored_by_config: int = 0  # measurements of a sensor switched off in ``sensors``
    frame_gaps: int = 0  # frame id jumped by more than one
    bad_stamps: int = 0  # stamp not after the previous frame's (duplicate or backwards)
    wheel_bridged: int = 0  # frames tied to the window by the wheel increment only
    velocity_bridged: int = 0  # frames tied by a constant-velocity bridge (large covariance)
    raw_fallbacks: int = 0  # raw-chain steps without the consecutive visual edge

    @property
    def rejected(self) -> int:
        """All rejected measurements."""
        return (
            self.rejected_nonfinite
            + self.rejected_not_ok
            + self.rejected_bad_pose
            + self.rejected_bad_cov
            + self.rejected_index
            + self.rejected_outside_window
        )

    @property
    def bridged(self) -> int:
        """Frames with no usable visual edge (wheel or constant-velocity bridge)."""
        return self.wheel_bridged + self.velocity_bridged


@dataclass(frozen=True)
class EdgeRecord:
    """What happened to one measurement (one row of ``edges.csv``).

    Attributes:
        i, j: frame ids.
        kind: "visual", "wheel", "gyro", "bridge" or "prior".
        status: "used" or "rejected".
        reason: why it was rejected, or "" when used.
    """

    i: int
    j: int
    kind: str
    status: str
    reason: str = ""


@dataclass(frozen=True)
class Rejection:
    """Why a measurement is not used.

    Attributes:
        counter: the :class:`SmootherStats` field that counts it.
        reason: the text recorded (and warned) with it.
    """

    counter: str
    reason: str


@dataclass
class Ledger:
    """The counters, the warnings issued and one :class:`EdgeRecord` per measurement;
    ``log``: whether warnings also go to the logger."""

    stats: SmootherStats = field(default_factory=SmootherStats)
    events: list[str] = field(default_factory=list)
    edges: list[EdgeRecord] = field(default_factory=list)
    log: bool = True

    def warn(self, message: str) -> None:
        """Keep a warning and log it (when :attr:`log`)."""
        self.events.append(message)
        if self.log:
            log.warning(message)

    def record(self, i: int, j: int, kind: str, reason: str = "") -> None:
        """Record measurement (i, j) of ``kind``: used, or rejected when ``reason`` is given."""
        self.edges.append(EdgeRecord(int(i), int(j), kind, "rejected" if reason else "used", reason))

    def count(self, i: int, j: int, kind: str, rejection: Rejection) -> None:
        """Count a measurement that is not used in ``stats.<counter>`` and record why."""
        setattr(self.stats, rejection.counter, getattr(self.stats, rejection.counter) + 1)
        self.record(i, j, kind, rejection.reason)

    def reject(self, k: int, i: int, j: int, kind: str, rejection: Rejection, what: str = "") -> None:
        """Count, record and warn about a measurement rejected at frame k."""
        self.count(i, j, kind, rejection)
        self.warn(f"frame {k}: rejected {what}{rejection.reason}")
