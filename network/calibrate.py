"""Covariance calibration (docs/network.md, "Procrustes and covariance"): one scale factor on the Procrustes covariance,
fit on validation pairs, checked on held-out pairs; optionally one more factor per frame
gap (:func:`gap_factor`), because pairs further apart (the graph's skip edges) err more
than their Procrustes covariance says.

For a pair with truth ``T_gt`` and estimate ``T_est = T_gt @ exp(xi)`` (local right
perturbation, the convention of the covariance), the normalised estimation error squared
is ``NEES = xi^T Sigma^-1 xi``; for a calibrated 3-DoF estimate it follows chi^2(3): mean 3,
median 2.366, 95 % below 7.815. Scaling Sigma by s divides NEES by s, so the fit is
``s = median(NEES) / 2.366`` (the median keeps gross mismatches from dominating).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from bevfg.geometry import se2_inverse, se2_log
from network.inference import gap_factor  # noqa: F401 (re-exported: calibration writes what it reads)

CHI2_3_MEDIAN = 2.3660
CHI2_3_95 = 7.8147


@dataclass(frozen=True)
class Consistency:
    n: int
    nees_mean: float
    nees_median: float
    coverage95: float  # fraction of pairs with NEES below the chi^2(3) 95 % bound

    def to_dict(self) -> dict:
        return asdict(self)


def nees(T_gt: np.ndarray, T_est: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(P,) NEES of estimates (P, 3, 3) with covariances (P, 3, 3) against the truth."""
    xi = se2_log(se2_inverse(T_gt) @ T_est)  # (P, 3) local error
    return np.einsum("pi,pij,pj->p", xi, np.linalg.inv(cov), xi)


def consistency(values: np.ndarray) -> Consistency:
    v = np.asarray(values, dtype=np.float64)
    return Consistency(len(v), float(v.mean()), float(np.median(v)), float(np.mean(v < CHI2_3_95)))


def fit_scale(values: np.ndarray) -> float:
    """The covariance scale that makes the median NEES that of chi^2(3)."""
    return float(np.median(values) / CHI2_3_MEDIAN)


@torch.no_grad()
def pair_predictions(model, store, rows: np.ndarray, batch: int = 8, attitude: str = "imu"):
    """Estimates and covariances (P, 3, 3) of pairs (P, 3) rows (seq, i, j) of a FrameStore.

    A levelled model (network ``attitude: given``) lifts each frame at the ``attitude``
    source's pitch and roll (:meth:`FrameStore.attitude_batch`: "imu", the sequences' own
    gyro integrated as the pipeline does; "gyro"; or "true").
    """
    model.eval()
    T, C = [], []
    given = model.cfg.attitude == "given"
    for b in range(0, len(rows), batch):
        img_i, img_j = store.batch(rows[b : b + batch], augment_seed=None, device="cpu")
        att = store.attitude_batch(rows[b : b + batch], "cpu", attitude) if given else None
        est = model(img_i, img_j, attitude=att)
        T.append(est.T_ij.double().numpy())
        C.append(est.cov.double().numpy())
    return np.concatenate(T), np.concatenate(C)
