"""Covariance calibration (docs/network.md, "Procrustes and covariance"): one scale factor on the Procrustes covariance,
fit on validation pairs, checked on held-out pairs; optionally one more factor per frame
gap (:func:`gap_factor`), because pairs further apart (the graph's skip edges) err more
than their Procrustes covariance says.

For a pair with truth ``T_gt`` and estimate ``T_est = T_gt @ exp(xi)`` (local right
perturbation, the convention of the covariance), the normalised estimation error squared
is ``NEES = xi^T Sigma^-1 xi``; for a calibrated 3-DoF estimate it follows chi^2(3): mean 3,
median 2.366, 95 % below 7.815. Scaling Sigma by s divides NEES by s, so the fit is
``s = median(NEES) / 2.366`` (the median keeps gross mismatches from dominating).

The edge shape (:func:`fit_edge_shape`, the card's ``calibration.edge_shape`` of one front end):
a front end whose steps are not the network's own (``bev-dwpvo-ground`` takes the forward motion
from a ground tracker, blends the yaw and derives the lateral motion from both) errs in another
shape than the Procrustes covariance states. Per frame gap, each axis's standard deviation gets
its own factor (fit so the median of the squared normalised error is chi^2(1)'s, 0.455), the
correlations are replaced by the normalised errors' robust (Gnanadesikan-Kettenring) ones, and one
more factor on all three makes the gap's median NEES chi^2(3)'s, as :func:`fit_scale` does (the
errors are heavier-tailed and more varied from edge to edge than one Gaussian: per axis right,
their joint NEES would still run high).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from bevfg.geometry import se2_inverse, se2_log
from network.inference import correlation_matrix, edge_shape_covariance, gap_factor  # noqa: F401 (re-exported)

CHI2_3_MEDIAN = 2.3660
CHI2_3_95 = 7.8147
CHI2_1_MEDIAN = 0.45494
MIN_EDGES_PER_GAP = 20  # fewer validation edges of a gap than this: no shape fit for it
_MIN_EIG = 0.05  # smallest eigenvalue kept in a fitted correlation matrix
_PAIRS = ((0, 1), (0, 2), (1, 2))  # the axes of r_xy, r_xt, r_yt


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
    xi = local_errors(T_gt, T_est)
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


def local_errors(T_gt: np.ndarray, T_est: np.ndarray) -> np.ndarray:
    """(P, 3) local errors ``xi`` (x, y, theta) of estimates (P, 3, 3): ``T_est = T_gt exp(xi)``."""
    return se2_log(se2_inverse(T_gt) @ T_est)


def robust_std(z: np.ndarray) -> float:
    """Standard deviation of zero-mean Gaussian values (N,) from their median square (chi^2(1) median)."""
    return float(np.sqrt(np.median(np.square(z)) / CHI2_1_MEDIAN))


def _mad(v: np.ndarray) -> float:
    return float(np.median(np.abs(v - np.median(v))))


def robust_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Gnanadesikan-Kettenring correlation of (N,) values: ``(s+^2 - s-^2) / (s+^2 + s-^2)``.

    ``s+``, ``s-``: median absolute deviations of ``u + v`` and ``u - v``, ``u``, ``v`` the values over
    their own MAD (for unit variances ``var(u +- v) = 2 +- 2 rho``). 0 where both are 0.
    """
    u, v = a / max(_mad(a), 1e-300), b / max(_mad(b), 1e-300)
    sp, sm = _mad(u + v) ** 2, _mad(u - v) ** 2
    return float((sp - sm) / (sp + sm)) if sp + sm > 0 else 0.0


def nearest_correlation(r: np.ndarray, min_eig: float = _MIN_EIG) -> np.ndarray:
    """(3,) correlations (r_xy, r_xt, r_yt) of a matrix with eigenvalues >= ``min_eig`` (then unit diagonal)."""
    C = correlation_matrix(r)
    lam, V = np.linalg.eigh(C)
    C = (V * np.maximum(lam, min_eig)) @ V.T
    d = np.sqrt(np.diag(C))
    C = C / np.outer(d, d)
    return np.array([C[0, 1], C[0, 2], C[1, 2]])


def fit_edge_shape(xi: np.ndarray, cov: np.ndarray, gap: np.ndarray, correlations: bool = True) -> dict:
    """The edge shape (``network.inference.edge_shape_covariance``) that fits errors to covariances.

    Args:
        xi: (P, 3) local errors of edges (:func:`local_errors`). cov: (P, 3, 3) their covariances
            before the shape (the network's, without gap factors). gap: (P,) their frame gaps.
        correlations: fit the correlations; False: none (a diagonal shape; the joint factor fit so).
    Returns:
        ``{"gaps", "scale", "corr", "n", "corr_measured"}``: per gap with at least
        ``MIN_EDGES_PER_GAP`` edges, the factors on each axis's standard deviation (times the joint
        factor of the module docstring), the correlations the shape uses, the number of edges and
        the normalised errors' correlations as measured.
    """
    xi, cov, gap = np.asarray(xi, float), np.asarray(cov, float), np.asarray(gap)
    z = xi / np.sqrt(np.diagonal(cov, axis1=1, axis2=2))  # (P, 3) errors in stated standard deviations
    out = {"gaps": [], "scale": [], "corr": [], "n": [], "corr_measured": []}
    for g in np.unique(gap):
        zg = z[gap == g]
        if len(zg) < MIN_EDGES_PER_GAP:
            continue
        s = np.array([robust_std(zg[:, a]) for a in range(3)])
        u = zg / s
        measured = nearest_correlation(np.array([robust_correlation(u[:, a], u[:, b]) for a, b in _PAIRS]))
        r = measured if correlations else np.zeros(3)
        C = correlation_matrix(r)
        s = s * np.sqrt(fit_scale(np.einsum("pi,ij,pj->p", u, np.linalg.inv(C), u)))  # joint median: chi^2(3)'s
        out["gaps"].append(int(g))
        out["scale"].append([float(v) for v in s])
        out["corr"].append([float(v) for v in r])
        out["corr_measured"].append([float(v) for v in measured])
        out["n"].append(len(zg))
    if not out["gaps"]:
        raise ValueError(f"no frame gap has {MIN_EDGES_PER_GAP} edges to fit an edge shape on ({len(gap)} edges)")
    return out
