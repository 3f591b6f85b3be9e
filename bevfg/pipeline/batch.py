"""``bevfg batch``: many sequences x many option sets, resumable, with a summary table.

Jobs come from a directory (every sequence found under it, one option set) or a YAML
file::

    out: runs/sim_test            # optional, the CLI's --out wins
    sequences:                    # sequence directories or dataset roots
      - data/sim/test
    variants:                     # optional: name -> RunOptions fields
      visual: {}
      wheel: {wheel: auto, graph: wheel}
      imu: {imu: auto, sequences: [drive_0001]}   # a variant may run on some sequences only

Each job writes into ``OUT/<variant>/<sequence>/``. A job runs in a temporary directory
beside its target and is renamed into place only when complete, so a crash or Ctrl-C
never leaves a half-written result; rerunning the batch skips finished jobs. Jobs run in
local worker processes (``--workers``) or as Ray tasks (``--backend ray``, on a local Ray or
an existing cluster: :mod:`bevfg.pipeline.ray_backend`), whose results come back to this
process and are written here.
"""

from __future__ import annotations

import json
import os
import shutil
import traceback
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from bevfg.config import from_dict, load_yaml
from bevfg.errors import BevfgError, ConfigError
from bevfg.eval.table import COLUMNS
from bevfg.io import atomic_write_text
from bevfg.pipeline.run import RunOptions, check_run_options
from bevfg.progress import progress_bar

#: The summary's columns: (row key, header, format), headers as in the run's own table
#: (:data:`bevfg.eval.COLUMNS`): the devkit's 3-D figures, then the planar ones.
SUMMARY_COLUMNS = tuple(
    (key, COLUMNS[key][0], COLUMNS[key][1])
    for key in (
        "rte_pct",
        "rre_deg_per_100m",
        "ate_se3_rmse_m",
        "ate_se3_mean_m",
        "ate_sim3_rmse_m",
        "ate_sim3_mean_m",
        "log2_se3_sim3",
        "d_scale",
        "path_ratio",
        "heading_err_deg",
        "rte2d_pct",
        "rre2d_deg_per_100m",
        "ate_se2_rmse_m",
        "ate_se2_mean_m",
        "lengths_m",
    )
)
DONE_FILE = "metrics.json"


@dataclass(frozen=True)
class BatchJob:
    variant: str
    sequence: str  # sequence directory
    name: str  # output folder name of the sequence
    options: RunOptions

    @property
    def key(self) -> str:
        return f"{self.variant}/{self.name}"


def _sequence_names(dirs: list[Path]) -> list[str]:
    """Short unique names: the folder name, prefixed by parents where names collide."""
    names = [d.name for d in dirs]
    depth = 1
    while len(set(names)) < len(names) and depth < 6:
        depth += 1
        names = ["_".join(d.parts[-depth:]) for d in dirs]
    return names


def expand_sequences(specs) -> list[Path]:
    from bevfg.data import list_sequences

    out = []
    for spec in specs:
        p = Path(spec)
        found = list_sequences(p) if p.exists() else []
        if not found:
            raise ConfigError(f"batch: no sequences found at {p}")
        out.extend(found)
    return out


def _variant_sequences(only, names: list[str], where: str) -> set[str]:
    """The sequence names a variant runs on: all of ``names``, or its ``sequences:`` list.

    A listed name matches a sequence whose name equals it or ends with ``_NAME``; one that
    matches none is an error naming the known sequences.
    """
    if only is None:
        return set(names)
    if isinstance(only, str) or not isinstance(only, list) or not only:
        raise ConfigError(f"{where}: 'sequences' must be a non-empty list of sequence names")
    chosen = set()
    for want in map(str, only):
        hits = [n for n in names if n == want or n.endswith("_" + want)]
        if not hits:
            raise ConfigError(f"{where}: no sequence named {want!r} (sequences: {', '.join(names)})")
        chosen.update(hits)
    return chosen


def jobs_from_spec(spec: str | Path, base: RunOptions | None = None) -> tuple[list[BatchJob], str | None]:
    """Jobs of a batch spec (directory or YAML) -> (jobs, the YAML's ``out`` if any).

    Every variant's options are checked (:func:`check_run_options`) before any job is made, so a
    bad front end, graph config or override fails the batch once, up front, naming the variant.
    """
    base = base or RunOptions()
    spec = Path(spec)
    variants = {"default": {}}
    out = None
    if spec.is_file():
        data = load_yaml(spec)
        unknown = set(data) - {"sequences", "variants", "out"}
        if unknown:
            raise ConfigError(f"{spec}: unknown key {sorted(unknown)[0]!r} (allowed: sequences, variants, out)")
        if not data.get("sequences"):
            raise ConfigError(f"{spec}: 'sequences' must list sequence directories or dataset roots")
        base_dir = spec.parent
        seq_specs = [p if Path(p).is_absolute() or Path(p).exists() else base_dir / p for p in data["sequences"]]
        variants = data.get("variants") or variants
        out = data.get("out")
    else:
        seq_specs = [spec]
    dirs = expand_sequences(seq_specs)
    names = _sequence_names(dirs)
    base_dict = {f.name: getattr(base, f.name) for f in fields(RunOptions)}
    jobs = []
    for vname, vopts in variants.items():
        if not isinstance(vopts, dict):
            raise ConfigError(f"{spec}: variant {vname!r} must be a mapping of run options")
        where = f"{spec}:variants.{vname}" if spec.is_file() else ""
        vopts = dict(vopts)
        only = _variant_sequences(vopts.pop("sequences", None), names, where or str(spec))
        if "graph_overrides" in vopts:  # added to the command line's, which win
            own = vopts["graph_overrides"]
            own = [own] if isinstance(own, str) else list(own or [])
            vopts["graph_overrides"] = [*own, *base.graph_overrides]
        opts = from_dict(RunOptions, {**base_dict, **vopts}, f"{spec}:variants.{vname}")
        check_run_options(opts, where)
        jobs += [BatchJob(str(vname), str(d), n, opts) for d, n in zip(dirs, names, strict=True) if n in only]
    return jobs, out


def is_done(job: BatchJob, out: Path) -> bool:
    return (out / job.variant / job.name / DONE_FILE).is_file()


def run_job(job: BatchJob, out: str | Path, threads: int = 0) -> dict:
    """Run one job into a temporary folder, then move it into place. Never raises."""
    from bevfg.pipeline.run import run_sequence

    if threads:
        import torch

        torch.set_num_threads(threads)
    out = Path(out)
    final = out / job.variant / job.name
    tmp = final.with_name(f".{job.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        result = run_sequence(job.sequence, tmp, job.options, progress=False)
        # The done marker is written last by run_sequence; the rename makes the job visible.
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        return {"job": job.key, "status": "done", "metrics": _rows(result.metrics), "fps": result.frames_per_s}
    except BaseException as e:  # report every failure and keep the batch going
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, KeyboardInterrupt):
            raise
        detail = str(e) if isinstance(e, BevfgError) else "".join(traceback.format_exception(e))[-2000:]
        return {"job": job.key, "status": "failed", "error": detail}


def _rows(metrics: dict) -> dict:
    return {name: m.get("row", {}) for name, m in metrics.items() if "row" in m}


def _load_done(job: BatchJob, out: Path) -> dict:
    data = json.loads((out / job.variant / job.name / DONE_FILE).read_text())
    return {"job": job.key, "status": "done", "metrics": _rows(data.get("metrics", {})), "fps": None}


def run_batch(
    jobs: list[BatchJob],
    out: str | Path,
    workers: int = 1,
    backend: str = "local",
    progress: bool = True,
    address: str | None = None,
) -> tuple[str, dict]:
    """Run every unfinished job; returns (summary table, summary dict), also written to OUT.

    ``address``: the Ray cluster to run on (backend "ray"; default ``RAY_ADDRESS``, else a local Ray).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*/.*.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    todo = [j for j in jobs if not is_done(j, out)]
    results = {j.key: _load_done(j, out) for j in jobs if is_done(j, out)}
    if progress and results:
        print(f"batch: {len(results)} of {len(jobs)} jobs already done, {len(todo)} to run")
    bar = progress_bar(total=len(todo), desc="batch", unit="job", disable=not progress)
    if backend == "ray":
        from bevfg.pipeline.ray_backend import run_on_ray

        def done(job, r):
            results[job.key] = r
            bar.update(1)

        run_on_ray(todo, out, workers, address, done)
    elif backend == "local" and workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        threads = max(1, (os.cpu_count() or 1) // workers)
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_job, j, str(out), threads): j for j in todo}
            for f in as_completed(futures):
                results[futures[f].key] = f.result()
                bar.update(1)
    elif backend == "local":
        for j in todo:
            results[j.key] = run_job(j, out)
            bar.update(1)
    else:
        raise BevfgError(f"unknown batch backend {backend!r} (local or ray)")
    bar.close()
    ordered = {j.key: results[j.key] for j in jobs}
    table, summary = summarize(ordered)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "summary.txt", table + "\n")
    return table, summary


def summarize(results: dict[str, dict]) -> tuple[str, dict]:
    """Per-sequence rows and per-variant means (the paper's table layout)."""
    rows, means = [], {}
    failed = []
    for key, r in results.items():
        if r["status"] != "done":
            failed.append(f"{key}: {r.get('error', r['status'])}".splitlines()[0])
            continue
        variant = key.split("/", 1)[0]
        for traj, row in r["metrics"].items():
            rows.append((key, traj, row))
            means.setdefault((variant, traj), []).append(row)
    header = ["job", "trajectory", *[c[1] for c in SUMMARY_COLUMNS]]

    def cells(row):
        return [("-" if row.get(k) is None else fmt.format(row[k])) for k, _, fmt in SUMMARY_COLUMNS]

    body = [[k, t, *cells(row)] for k, t, row in rows]
    mean_rows = {}
    for (variant, traj), rs in means.items():
        m = {}
        for k, _, _ in SUMMARY_COLUMNS:
            vals = [r[k] for r in rs if r.get(k) is not None]
            if k == "lengths_m":  # text: kept when every job used the same lengths
                m[k] = vals[0] if vals and all(v == vals[0] for v in vals) else None
            else:
                m[k] = float(np.mean(vals)) if vals else None
        mean_rows[f"{variant}/{traj}"] = m
        # "average": the mean over jobs of each column (not to be read as the ATE's mean statistic)
        body.append([f"{variant}/average of {len(rs)}", traj, *cells(m)])
    widths = [max(len(str(r[i])) for r in [header, *body]) for i in range(len(header))]

    def fmt_line(c):
        return "  ".join(s.ljust(w) if i < 2 else s.rjust(w) for i, (s, w) in enumerate(zip(c, widths, strict=True)))

    lines = [fmt_line(header), "  ".join("-" * w for w in widths), *map(fmt_line, body)]
    lines += [f"FAILED {f}" for f in failed]
    summary = {"jobs": results, "means": mean_rows, "failed": failed}
    return "\n".join(lines), summary


def with_options(jobs: list[BatchJob], **changes) -> list[BatchJob]:
    return [replace(j, options=replace(j.options, **changes)) for j in jobs]
