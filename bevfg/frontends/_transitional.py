"""Old names kept while network/study.py and scripts/ move to experiments/; delete with their imports.

Each maps onto the new API:

- ``bevfg.frontends.ipm.ransac_procrustes_2d(q_j, p_i, var)`` (``dst ≈ T src``; ``.T``) is
  ``bevfg.frontends.procrustes.ransac_procrustes(p_i, q_j, var)`` (``.T_ij``).
- ``IpmFrontEnd.match_fits(ci, cj, prior, whole_y_max)`` is ``corr = fe.correspondences(ci, cj, prior)``,
  then ``fe.fit(ci, cj, corr)`` and ``fe.fit_corridor(ci, cj, corr, whole_y_max)``.
- ``bevfg.frontends.ipm.refine_forward`` / ``blend_yaw`` and ``bevfg.frontends.network.GroundRefinedFrontEnd``
  live in :mod:`bevfg.frontends.ground_refined`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.frontends.ipm import IpmFrontEnd
from bevfg.frontends.procrustes import ransac_procrustes


@dataclass(frozen=True)
class _OldRansac:
    T: np.ndarray  # (3, 3) T_ij
    inliers: np.ndarray
    ok: bool
    iterations: int


def ransac_procrustes_2d(src: np.ndarray, dst: np.ndarray, var: np.ndarray, **options) -> _OldRansac:
    """``dst ≈ T src``: :func:`bevfg.frontends.procrustes.ransac_procrustes` (dst, src, var) with ``.T``."""
    res = ransac_procrustes(dst, src, var, **options)
    return _OldRansac(res.T_ij, res.inliers, res.ok, res.iterations)


def _match_fits(self: IpmFrontEnd, code_i, code_j, prior=None, whole_y_max=None):
    """``fit`` and ``fit_corridor`` of one ``correspondences`` (the second is the first where it would repeat it)."""
    corr = self.correspondences(code_i, code_j, prior)
    near = self.fit(code_i, code_j, corr)
    if whole_y_max is None and (self.fit_x_max is None or near.diagnostics.get("fit_near") == 0.0):
        return near, near
    return near, self.fit_corridor(code_i, code_j, corr, whole_y_max)


IpmFrontEnd.match_fits = _match_fits
