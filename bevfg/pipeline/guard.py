"""Guards on a learned front end's forward motion: against a reference, and along its own chain.

:class:`ForwardCheck` compares the forward motions of a learned front end's consecutive edges
with a reference that does not come from the model (the wheel's distance over the same
interval, or a geometric front end's edge) over a window of edges. It reports a disagreement
when both

- the ratio of the summed forward motions, learned / reference, is outside ``[lo, hi]``, and
- the chi-square of the differences with the two stated variances,
  ``sum (l - r)^2 / (var_l + var_r)``, exceeds its ``1 - alpha`` quantile with one degree of
  freedom per edge,

so that neither a tiny bias with optimistic covariances nor a large scatter within them
switches the front end. Against a geometric reference the test is one-sided (``hi`` infinite):
a learned model out of its domain shrinks the motion (0.1-0.5x on real roads), while a
training-free ground-plane estimate mostly fails by losing the ground features and
underestimating (on the simulator's demo world the IPM front end's first forward motions are
a median 0.6x the learned ones, which are within 10 % of the truth).

:func:`skip_edge_verdict` checks a skip edge against the chain of consecutive edges it spans:
a forward motion outside ``[1/ratio_max, ratio_max]`` of the chain's, or a heading change more
than ``yaw_max`` from the chain's, is rejected; one whose forward or heading difference exceeds
``gate`` standard deviations has its covariance inflated until neither does.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np

__all__ = ["ForwardCheck", "SkipVerdict", "chi2_quantile", "forward", "skip_edge_verdict"]


def forward(T: np.ndarray, cov: np.ndarray | None) -> tuple[float, float]:
    """(distance m, its variance m²) of an SE(2) step (3, 3) with covariance (3, 3) in (x, y, theta).

    The variance is the covariance's xy block along the step's direction (its x variance for a
    step too short to have one; 1e6 without a covariance).
    """
    t = np.asarray(T, dtype=np.float64)[:2, 2]
    d = float(np.hypot(*t))
    if cov is None:
        return d, 1e6
    C = np.asarray(cov, dtype=np.float64)[:2, :2]
    u = t / d if d > 1e-6 else np.array([1.0, 0.0])
    return d, float(u @ C @ u)


@dataclass(frozen=True)
class ForwardCheck:
    """Settings of the learned-vs-reference test on a window of consecutive edges."""

    min_edges: int = 6  # no verdict on fewer edges
    window: int = 20  # the last this many edges are tested
    lo: float = 0.67  # smallest learned / reference ratio of summed forward motions
    hi: float = 1.5  # largest; float("inf") for a one-sided test
    alpha: float = 1e-3  # chi-square significance

    def one_sided(self) -> ForwardCheck:
        """The same check without an upper bound: only a learned motion shorter than the reference fails."""
        return replace(self, hi=float("inf"))


class ForwardMonitor:
    """Running :class:`ForwardCheck`: ``add`` one edge pair, ``verdict`` on the window."""

    def __init__(self, check: ForwardCheck, reference: str):
        self.check = check
        self.reference = reference  # what the reference is, for messages ("wheel", "ipm", ...)
        self.pairs: deque[tuple[float, float, float, float]] = deque(maxlen=check.window)
        self.tested = 0
        self._seen: deque[tuple[int, int]] = deque(maxlen=4 * check.window)  # recent edges, in order

    def add(self, learned: tuple[float, float], ref: tuple[float, float], edge: tuple[int, int] | None = None) -> None:
        """One consecutive edge: (distance, variance) of the learned step and of the reference's.

        ``edge``: its (i, j) frame indices; an edge added before (a probe's, met again by the
        run) is not counted twice.
        """
        if edge is not None:
            if edge in self._seen:
                return
            self._seen.append(edge)
        self.pairs.append((*learned, *ref))
        self.tested += 1

    def ratio(self) -> float | None:
        """Summed learned / summed reference forward motion over the window (None: too few, or no motion)."""
        if len(self.pairs) < self.check.min_edges:
            return None
        a = np.asarray(self.pairs)
        ref = a[:, 2].sum()
        return float(a[:, 0].sum() / ref) if ref > 1e-3 else None

    def verdict(self) -> str | None:
        """None while the learned steps agree with the reference, else why they do not."""
        r = self.ratio()
        if r is None or self.check.lo <= r <= self.check.hi:
            return None
        a = np.asarray(self.pairs)
        x2 = float(np.sum((a[:, 0] - a[:, 2]) ** 2 / np.maximum(a[:, 1] + a[:, 3], 1e-12)))
        limit = chi2_quantile(1 - self.check.alpha, len(a))
        if x2 <= limit:
            return None
        return (
            f"the learned forward motion is {r:.2f}x the {self.reference}'s over {len(a)} consecutive edges "
            f"(allowed {self.check.lo:g}..{self.check.hi:g}; chi-square {x2:.0f} > {limit:.0f})"
        )


def chi2_quantile(p: float, k: int) -> float:
    """The ``p`` quantile of chi-square with ``k`` degrees of freedom (Wilson-Hilferty).

    ``k (1 - 2/(9k) + z_p sqrt(2/(9k)))³`` with z_p the standard normal quantile; against the exact
    quantile within 1.2 % for k >= 6 at p = 0.999 and within 0.3 % for p <= 0.99 (tested). Used
    instead of scipy.stats, whose import costs ~70 MB of resident memory.
    """
    if not 0.0 < p < 1.0 or k < 1:
        raise ValueError(f"chi2_quantile: need 0 < p < 1 and k >= 1, got p={p}, k={k}")
    z = NormalDist().inv_cdf(p)
    c = 2.0 / (9.0 * k)
    return float(k * max(1.0 - c + z * np.sqrt(c), 0.0) ** 3)


@dataclass(frozen=True)
class SkipVerdict:
    """What to do with a skip edge: keep it (``scale`` 1), inflate its covariance, or reject it."""

    ratio: float  # edge / chain forward motion
    z: float  # the larger of the forward and heading differences, in standard deviations
    scale: float  # covariance factor (>= 1); 0 = rejected
    yaw_diff: float = 0.0  # edge - chain heading change, rad (0 when not checked)

    @property
    def rejected(self) -> bool:
        return self.scale == 0.0


YAW_MAX = np.radians(5.0)  # a skip edge's heading change this far from its chain's is rejected


def _inflation(diff: float, var: float, var_chain: float, gate: float) -> float:
    """Factor (>= 1) on ``var`` that brings ``diff`` to ``gate`` standard deviations of ``var + var_chain``."""
    return max((diff**2 / gate**2 - var_chain) / max(var, 1e-12), 1.0)


def skip_edge_verdict(
    edge: tuple[float, float],
    chain: tuple[float, float],
    ratio_max: float = 2.0,
    gate: float = 3.0,
    yaw: tuple[tuple[float, float], tuple[float, float]] | None = None,
    yaw_max: float = YAW_MAX,
) -> SkipVerdict:
    """Check a skip edge's (distance, variance) against its chain of consecutive edges' (distance, variance).

    ``yaw``: ((heading change, variance) of the edge, (the same) of the chain), rad and rad².
    Rejected (``scale`` 0) when the distances differ by more than ``ratio_max`` either way
    (chains shorter than 0.2 m are not judged by ratio) or the heading changes by more than
    ``yaw_max``; otherwise the covariance factor that brings each difference to at most
    ``gate`` standard deviations, else 1.
    """
    (d, var), (dc, varc) = edge, chain
    ratio = d / dc if dc > 1e-6 else float("inf")
    z = abs(d - dc) / np.sqrt(max(var + varc, 1e-12))
    dyaw, scale = 0.0, 1.0
    if z > gate:
        scale = _inflation(d - dc, var, varc, gate)
    if yaw is not None:
        (a, var_a), (ac, var_ac) = yaw
        dyaw = float(np.arctan2(np.sin(a - ac), np.cos(a - ac)))
        z_yaw = abs(dyaw) / np.sqrt(max(var_a + var_ac, 1e-12))
        if z_yaw > gate:
            scale = max(scale, _inflation(dyaw, var_a, var_ac, gate))
        z = max(z, z_yaw)
    if (dc > 0.2 and not 1.0 / ratio_max <= ratio <= ratio_max) or abs(dyaw) > yaw_max:
        return SkipVerdict(ratio, float(z), 0.0, dyaw)
    return SkipVerdict(ratio, float(z), float(scale), dyaw)
