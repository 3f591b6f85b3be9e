"""experiments.real_table reads a batch's metrics.json files into the docs' table."""

import json

from experiments.real_table import rows


def test_rows_read_each_job(tmp_path):
    raw = {"rte_pct": 2.5, "rre_deg_per_100m": 1.0, "rte2d_pct": 1.5, "ate_se3_rmse_m": 0.25, "path_ratio": 0.98}
    smoothed = {**raw, "rte_pct": 2.0, "heading_err_deg": -0.5}
    job = tmp_path / "auto" / "clip"
    job.mkdir(parents=True)
    run = {"frontend": {"name": "mono-ground"}, "frontend_choice": {"frontend": "mono-ground"}, "frames_per_s": 4.25}
    metrics = {
        "run": run,
        "metrics": {"raw": {"row": raw}, "smoothed": {"row": smoothed}},
    }
    (job / "metrics.json").write_text(json.dumps(metrics))
    header, _, line = rows(tmp_path)
    assert header.count("|") == line.count("|")
    assert line == (
        "| auto | clip | mono-ground | 2.50 → 2.00 | 1.00 → 1.00 | 1.50 → 1.50 | 0.25 → 0.25 "
        "| 0.980 → 0.980 | – → -0.5 | 4.2 |"
    )
