"""Evaluation as in the paper: RTE/RRE (KITTI protocol), ATE after SE(3)/Sim(3) (and
SE(2)/Sim(2)) Umeyama alignment, log2(ATE_SE3/ATE_Sim3), D_scale, scale by the first
metres of ground truth. Pure numpy; plots live in :mod:`bevfg.eval.plots` (matplotlib,
imported only there). See docs/eval.md.
"""

from bevfg.eval._checks import EvalError
from bevfg.eval.alignment import Align, Similarity, umeyama
from bevfg.eval.association import Association, AssociationResult, associate
from bevfg.eval.evaluate import EvalResult, evaluate, short_lengths
from bevfg.eval.metrics import KITTI_LENGTHS, AteResult, LengthError, RteRreResult, ate, log2_ratio, rte_rre
from bevfg.eval.scale import (
    ScaleDriftResult,
    ScaleFirstResult,
    scale_by_first_m,
    scale_drift,
    scale_segments,
    scale_trajectory,
)
from bevfg.eval.table import COLUMNS, format_table

__all__ = [
    "COLUMNS",
    "KITTI_LENGTHS",
    "Align",
    "Association",
    "AssociationResult",
    "AteResult",
    "EvalError",
    "EvalResult",
    "LengthError",
    "RteRreResult",
    "ScaleDriftResult",
    "ScaleFirstResult",
    "Similarity",
    "associate",
    "ate",
    "evaluate",
    "format_table",
    "log2_ratio",
    "rte_rre",
    "scale_by_first_m",
    "scale_drift",
    "scale_segments",
    "scale_trajectory",
    "short_lengths",
    "umeyama",
]
