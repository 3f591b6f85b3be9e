"""compare_variants: paired means, medians and win counts over the sequences both variants finished."""

from __future__ import annotations

import json

import pytest

from experiments.diagnoses import compare_variants


@pytest.fixture(scope="module")
def cmp():
    return compare_variants


def _job(rte, status="done"):
    row = {"rte_pct": rte, "rre_deg_per_100m": 1.0, "ate_se3_rmse_m": rte / 2, "d_scale": 0.1}
    return {"status": status, "metrics": {"raw": row}}


def test_paired_rows_count_wins_on_common_sequences_only(cmp, tmp_path, capsys):
    jobs = {
        "a/1": _job(3.0), "a/2": _job(2.0), "a/3": _job(5.0), "a/4": _job(1.0),
        "b/1": _job(1.0), "b/2": _job(4.0), "b/3": _job(4.0), "b/4": _job(0.5, status="failed"),
    }  # fmt: skip
    rows = {r["metric"]: r for r in cmp.paired_rows(jobs, "a", "b")}
    rte = rows["RTE %"]
    assert rte["n"] == 3 and rte["b_better"] == 2  # world 4 failed for b: left out
    assert rte["mean_a"] == pytest.approx(10 / 3) and rte["mean_b"] == pytest.approx(3.0)
    assert rte["median_a"] == 3.0 and rte["median_b"] == 4.0
    assert rows["RRE °/100 m"]["b_better"] == 0  # ties are not wins
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"jobs": jobs}))
    assert cmp.main([str(summary), "a", "b", "--sequences", "1,2"]) == 0
    assert "| a | b | raw | RTE % | 2.5 | 2.5 | 2.5 | 2.5 | 1/2 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cmp.paired_rows(jobs, "a", "c")
