"""The plain-text table of :class:`bevfg.eval.EvalResult` rows (``bevfg eval``, ``bevfg run``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bevfg.eval.evaluate import EvalResult

#: Table columns: row() key -> (header, format). None values print as "-".
COLUMNS: dict[str, tuple[str, str]] = {
    "rte_pct": ("RTE %", "{:.2f}"),
    "rre_deg_per_100m": ("RRE °/100m", "{:.2f}"),
    "rte2d_pct": ("RTE planar %", "{:.2f}"),
    "rre2d_deg_per_100m": ("RRE planar °/100m", "{:.2f}"),
    "ate_se3_rmse_m": ("ATE SE3 rmse m", "{:.3f}"),
    "ate_se3_mean_m": ("ATE SE3 mean m", "{:.3f}"),
    "ate_sim3_rmse_m": ("ATE Sim3 rmse m", "{:.3f}"),
    "ate_sim3_mean_m": ("ATE Sim3 mean m", "{:.3f}"),
    "ate_se2_rmse_m": ("ATE planar SE2 rmse m", "{:.3f}"),
    "ate_se2_mean_m": ("ATE planar SE2 mean m", "{:.3f}"),
    "log2_se3_sim3": ("log2(SE3/Sim3)", "{:.3f}"),
    "d_scale": ("D_scale", "{:.4f}"),
    "scale": ("scale", "{:.4f}"),
    "path_ratio": ("path ratio", "{:.3f}"),
    "heading_err_deg": ("heading err °", "{:+.2f}"),
    "n_matched": ("N", "{:d}"),
    "lengths_m": ("lengths m", "{}"),
}


def format_table(rows: dict[str, EvalResult]) -> str:
    """Plain-text table, one row per estimate, the columns of :meth:`EvalResult.row`
    (columns that are None for every row are left out), then what each protocol computes
    (:meth:`EvalResult.protocol_text`, once per distinct text) and the notes: those every row
    has once, then each row's own."""
    if not rows:
        return "(no estimates)"
    data = {name: r.row() for name, r in rows.items()}
    keys = [k for k in COLUMNS if any(d[k] is not None for d in data.values())]
    header = ["estimate"] + [COLUMNS[k][0] for k in keys]
    body = []
    for name, d in data.items():
        cells = [name]
        for k in keys:
            v = d[k]
            cells.append("-" if v is None else COLUMNS[k][1].format(v))
        body.append(cells)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

    def line(cells):
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    out = [line(header), "  ".join("-" * w for w in widths), *(line(c) for c in body)]
    for text in dict.fromkeys(r.protocol_text() for r in rows.values()):
        out.append(f"protocol: {text}")
    shared = []
    if len(rows) > 1:
        shared = [n for n in next(iter(rows.values())).notes if all(n in r.notes for r in rows.values())]
    out.extend(f"note: {n}" for n in shared)
    for name, r in rows.items():
        out.extend(f"note [{name}]: {n}" for n in r.notes if n not in shared)
    return "\n".join(out)
