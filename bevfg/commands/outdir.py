"""The rule for an existing output directory, the same for every command that writes one.

A command writes into OUT when it does not exist or is empty. A non-empty OUT that holds the
command's own results is continued by the commands that resume (`adapt`, `batch`, `sim`, `train`:
finished work is skipped) and refused by the others (`run`, `fuse`, `export`); one that holds
anything else is refused by all. ``--force`` writes into it anyway (files of the same name are
replaced). The refusal names OUT, what it found there and the way out, before any work starts.
"""

from __future__ import annotations

from pathlib import Path

from bevfg.errors import BevfgError

#: command -> names (glob patterns) in OUT that mark its results (any one is enough).
OWN_RESULTS: dict[str, tuple[str, ...]] = {
    "run": ("metrics.json", "edges.csv", "report.md"),
    "fuse": ("metrics.json", "edges.csv", "report.md"),  # the layout of run's
    "batch": ("summary.json", "*/*/metrics.json", "*/.*.tmp-*"),  # a summary, finished or unfinished jobs
    "sim": ("sequences", "poses", "splits", ".partial"),
    "train": ("last.ckpt", "final.ckpt", "log.csv", "network.yaml"),
    "export": ("model_card.json", "model.pt", "encoder.onnx"),
    "adapt": ("adapt.json", "train/last.ckpt", "labels/*.npz"),
}
#: The commands that continue their own results in OUT.
RESUMES = ("adapt", "batch", "sim", "train")


def holds_results_of(out: Path) -> list[str]:
    """The commands whose results ``out`` holds (by the names in :data:`OWN_RESULTS`)."""
    return [cmd for cmd, names in OWN_RESULTS.items() if any(next(out.glob(n), None) for n in names)]


def check_out_dir(out: str | Path, command: str, force: bool = False) -> None:
    """Raise BevfgError when ``command`` may not write into ``out`` (the module's rule)."""
    out = Path(out)
    if force or not out.exists():
        return
    if not out.is_dir():
        raise BevfgError(f"{out}: is a file, not an output directory")
    entries = sorted(p.name for p in out.iterdir())
    if not entries:
        return
    owners = holds_results_of(out)
    if command in owners and command in RESUMES:
        return
    if command in owners:
        alike = " or ".join(f"`bevfg {c}`" for c in owners if OWN_RESULTS[c] == OWN_RESULTS[command])
        raise BevfgError(
            f"{out}: holds the results of an earlier {alike}; give --force to replace them, or another output directory"
        )
    what = f"the results of `bevfg {owners[0]}`" if owners else f"other files ({', '.join(entries[:3])}"
    what += "" if owners else (", ...)" if len(entries) > 3 else ")")
    raise BevfgError(
        f"{out}: is not empty and holds {what}, not those of `bevfg {command}`; give --force to write "
        "into it anyway, or another output directory"
    )
