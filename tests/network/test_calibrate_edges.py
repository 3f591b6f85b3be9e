"""scripts/calibrate_edges.py: the edge shape fit from run directories, written into a model card."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from bevfg.errors import BevfgError
from bevfg.geometry import se2, se2_exp, se2_xyt

_SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "calibrate_edges.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("calibrate_edges", _SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _write_run(run: Path, rng, n: int, factors: dict[int, float], k: float, frontend: str) -> None:
    """A run whose edges (gaps 3, 6) state cov = factor(gap) * S and err with cov k * S (S diagonal, per edge)."""
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"options:\n  frontend: {frontend}\n")
    head = "i,j,x,y,theta,cov_xx,cov_xy,cov_xt,cov_yy,cov_yt,cov_tt,ok,gt_x,gt_y,gt_theta"
    lines = [head]
    for m in range(n):
        gap = (3, 6)[m % 2]
        S = np.diag([0.1, 0.05, 0.01]) ** 2 * rng.uniform(0.5, 2.0)
        T_gt = se2(rng.uniform(0, 3), rng.normal(0, 0.1), rng.normal(0, 0.05))
        T = T_gt @ se2_exp(rng.multivariate_normal(np.zeros(3), k * S))
        c = factors[gap] * S
        vals = [m, m + gap, *se2_xyt(T), c[0, 0], 0, 0, c[1, 1], 0, c[2, 2], 1, *se2_xyt(T_gt)]
        lines.append(",".join(f"{v:.12g}" for v in vals))
    lines.append(f"{n},{n + 3},0,0,0,1,0,0,1,0,1,0,nan,nan,nan")  # not ok, no truth: left out
    (run / "edges.csv").write_text("\n".join(lines) + "\n")


def test_fit_undoes_the_gap_factors_and_writes_the_card(script, tmp_path):
    rng = np.random.default_rng(7)
    gf = {"gaps": [3, 6], "factors": [1.0, 4.0]}
    runs = [tmp_path / f"run{r}" for r in range(2)]
    for run in runs:
        _write_run(run, rng, 2000, {3: 1.0, 6: 4.0}, k=0.25, frontend="bev-dwpvo-ground")
    model = tmp_path / "model"
    model.mkdir()
    (model / "model_card.json").write_text(json.dumps({"calibration": {"gap_factors": gf}}))
    script.main([*map(str, runs), "--model", str(model), "--frontend", "bev-dwpvo-ground"])
    card = json.loads((model / "model_card.json").read_text())
    shape = card["calibration"]["edge_shape"]["bev-dwpvo-ground"]
    assert card["calibration"]["gap_factors"] == gf and shape["gaps"] == [3, 6] and shape["n"] == [2000, 2000]
    # errors of std 0.5 S^(1/2) at both gaps, S the covariance before the gap factors
    np.testing.assert_allclose(shape["scale"], 0.5, rtol=0.08)
    np.testing.assert_allclose(shape["corr"], 0.0, atol=0.15)  # sampling std 0.04 (2000 edges a gap)
    assert shape["val_by_gap"]["after"]["6"]["nees_median"] == pytest.approx(2.366, rel=1e-6)
    assert shape["val_by_gap"]["before"]["6"]["nees_median"] == pytest.approx(2.366 * 0.25 / 4, rel=0.2)
    with pytest.raises(BevfgError, match="has an edge shape"):
        script.main([*map(str, runs), "--model", str(model), "--frontend", "bev-dwpvo-ground"])
    with pytest.raises(BevfgError, match="not 'bev-dwpvo'"):
        script.main([*map(str, runs), "--model", str(model), "--frontend", "bev-dwpvo"])
