"""Batch jobs as Ray tasks: on a local Ray, or on an existing cluster (docs/scale.md).

:func:`run_on_ray` connects to the cluster at ``address`` (``--address``, else the
``RAY_ADDRESS`` environment variable; ``auto`` finds the one this machine belongs to) and
passes no resources of its own then; without an address it starts a local Ray with
``workers`` CPUs. Each job is one task of one CPU (:func:`run_packed`): it reads its sequence
on the node it lands on, runs into a temporary folder there and returns the folder's files;
the driver writes them into ``OUT/<variant>/<sequence>/`` atomically (:func:`write_job_files`),
so the cluster needs no shared output disk and a lost task leaves nothing behind. What every
node must see: the bevfg installation (the same Python environment) and the input
sequences at the driver's path; a job whose sequence its node cannot see fails with a
message naming both. A task whose worker or node dies is retried (``RETRIES`` times), then
reported as failed; Ctrl-C cancels the tasks still pending.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
from collections.abc import Callable
from pathlib import Path

from bevfg.errors import BevfgError

__all__ = ["RETRIES", "run_on_ray", "run_packed", "write_job_files"]

#: How often Ray reruns a task whose worker process or node died before it ends as failed.
RETRIES = 3


def run_packed(job, threads: int = 1) -> dict:
    """Run ``job`` (a :class:`~bevfg.pipeline.batch.BatchJob`) on this node; its result with ``files``.

    Returns ``run_job``'s dict plus ``node`` (this host's name) and, for a finished job,
    ``files`` {path relative to the job's folder: bytes}. Never raises for a failed job.
    """
    from bevfg.pipeline.batch import run_job

    node = socket.gethostname()
    if not Path(job.sequence).is_dir():
        return {
            "job": job.key,
            "status": "failed",
            "node": node,
            "error": f"sequence {job.sequence} is not visible on node {node}: every Ray node must see the "
            "input sequences at the path the driver gives",
        }
    with tempfile.TemporaryDirectory(prefix="bevfg-job-") as tmp:
        result = run_job(job, tmp, threads)
        if result["status"] == "done":
            folder = Path(tmp) / job.variant / job.name
            result["files"] = {
                str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
            }
    return {**result, "node": node}


def write_job_files(job, out: Path, files: dict[str, bytes]) -> None:
    """Write a job's returned files into ``out/<variant>/<name>/``: a temporary folder, renamed into place."""
    final = Path(out) / job.variant / job.name
    tmp = final.with_name(f".{job.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for rel, data in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _connect(ray, workers: int, address: str | None) -> bool:
    """Connect to the cluster at ``address`` or start a local Ray; True when this call did either."""
    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address, log_to_driver=False)  # the cluster's resources: none given here
    else:
        ray.init(num_cpus=workers if workers > 1 else None, include_dashboard=False, log_to_driver=False)
    return True


def _lost(job, err: Exception) -> dict:
    first = (str(err).strip().splitlines() or [""])[0]
    return {
        "job": job.key,
        "status": "failed",
        "error": f"lost on the Ray cluster (after {RETRIES} retries): {type(err).__name__}: {first}",
    }


def run_on_ray(jobs: list, out: Path, workers: int, address: str | None, on_result: Callable) -> None:
    """Run ``jobs`` as Ray tasks, write each finished one into ``out`` and call ``on_result(job, result)``."""
    try:
        import ray
    except ImportError:
        raise BevfgError("--backend ray needs Ray: pip install 'bevfg[ray]'") from None
    address = address or os.environ.get("RAY_ADDRESS") or None
    started = _connect(ray, workers, address)
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(run_packed)
    pending = {task.remote(j, 1): j for j in jobs}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayError as e:  # its worker or node died, and so did every retry
                result = _lost(job, e)
            files = result.pop("files", None)
            if files is not None:
                write_job_files(job, out, files)
            on_result(job, result)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
