"""The real-data table of docs/results.md from a finished ``bevfg batch`` output directory.

    bevfg batch configs/batch/real_kitti.yaml --workers 2 --out runs/real_kitti
    python -m experiments.real_table runs/real_kitti > table.md

One row per job (variant x clip): the front end the run used, raw and smoothed devkit 3-D
RTE / RRE and planar RTE, ATE SE3 rmse, path-length ratio and heading error of the raw
chain and of the smoothed output, and the run's frames/s — read from each job's
metrics.json as ``bevfg run`` wrote it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _f(x, fmt):
    return "–" if x is None else fmt.format(x)


_COLUMNS = (
    ("rte_pct", "{:.2f}"),
    ("rre_deg_per_100m", "{:.2f}"),
    ("rte2d_pct", "{:.2f}"),
    ("ate_se3_rmse_m", "{:.2f}"),
    ("path_ratio", "{:.3f}"),
    ("heading_err_deg", "{:+.1f}"),
)


def rows(out: Path) -> list[str]:
    lines = [
        "| variant | clip | front end used | RTE % raw → smoothed | RRE °/100 m raw → sm. | RTE planar % raw → sm. "
        "| ATE SE3 rmse m raw → sm. | path ratio raw → sm. | heading err ° raw → sm. | frames/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m_path in sorted(out.glob("*/*/metrics.json"), key=lambda p: (p.parent.parent.name, p.parent.name)):
        m = json.loads(m_path.read_text())
        raw, sm = m["metrics"]["raw"]["row"], m["metrics"]["smoothed"]["row"]
        used = m["run"].get("frontend_choice", {}).get("frontend") or m["run"]["frontend"]["name"]

        cells = [m_path.parent.parent.name, m_path.parent.name, used]
        for key, fmt in _COLUMNS:
            cells.append(f"{_f(raw.get(key), fmt)} → {_f(sm.get(key), fmt)}")
        cells.append(f"{m['run']['frames_per_s']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the batch's output directory")
    print("\n".join(rows(ap.parse_args().out)))


if __name__ == "__main__":
    main()
