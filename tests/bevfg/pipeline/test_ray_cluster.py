"""``bevfg batch --backend ray`` on a real two-node Ray cluster, against the local backend.

The cluster is two ``ray start`` processes on this machine (a head and a node joining it with
``--address``, one CPU each, a 100 MB object store); the batch runs as a separate ``bevfg batch``
process connecting with ``--address``, as on a cluster of machines. Each node is stopped through
its own process group in a ``finally``.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from bevfg.pipeline.batch import BatchJob, jobs_from_spec, run_batch
from bevfg.pipeline.run import RunOptions
from tests.conftest import REPO, TINY_SIM

OPTIONS = ["--frontend", "ipm", "--wheel", "auto"]


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _env() -> dict:
    # Token authentication off for the head, the node, `ray status` and the driver alike: Ray turns it
    # on wherever ~/.ray/auth_token exists (a local Ray writes one), and `ray status` sends no token.
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0",
            "RAY_AUTH_MODE": "disabled"}  # fmt: skip


def _start_node(args: list[str], log: Path) -> subprocess.Popen:
    ray = Path(sys.executable).parent / "ray"
    common = ["--block", "--num-cpus", "1", "--object-store-memory", str(100 * 2**20), "--disable-usage-stats"]
    return subprocess.Popen([str(ray), "start", *common, *args], env=_env(), stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip


def _wait_for_nodes(address: str, n: int, timeout: float = 150.0) -> None:
    ray = Path(sys.executable).parent / "ray"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        p = subprocess.run([str(ray), "status", "--address", address], env=_env(), capture_output=True, text=True)
        if p.returncode == 0 and p.stdout.count(" node_") >= n and f"/{n}.0 CPU" in p.stdout:
            return
        time.sleep(2)
    raise AssertionError(f"the Ray cluster at {address} did not reach {n} nodes in {timeout} s")


def _stop(nodes: list[subprocess.Popen]) -> None:
    """SIGTERM each node's process group, then SIGKILL what is left after 20 s."""
    for p in nodes:
        os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 20
    for p in nodes:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(p.pid, signal.SIGKILL)  # its children too, whether or not it has exited
        except ProcessLookupError:
            pass
        p.wait()


@pytest.fixture(scope="module")
def four_sequences(tmp_path_factory) -> Path:
    """A dataset root with four short simulated drives (30 frames, over 10 m each, different worlds)."""
    from bevfg.sim import load_sim_config, simulate

    root = tmp_path_factory.mktemp("four")
    cfg = load_sim_config(None, [*TINY_SIM, "frames=30"])
    for k in range(4):
        simulate(cfg, root, f"0{k}", 5100 + k, progress=False)
    return root


@pytest.mark.slow
def test_batch_on_a_two_node_cluster_equals_the_local_backend(four_sequences, tmp_path):
    pytest.importorskip("ray")
    jobs, _ = jobs_from_spec(four_sequences, RunOptions(frontend="ipm", wheel="auto"))
    local_table, local = run_batch(jobs, tmp_path / "local", progress=False)
    assert len(jobs) == 4 and not local["failed"]

    gcs, *agent_ports = _free_ports(5)
    address = f"127.0.0.1:{gcs}"
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's socket paths must stay short
    nodes = []
    try:
        nodes.append(_start_node(["--head", "--port", str(gcs), "--include-dashboard=false", "--temp-dir", temp,
                                  "--dashboard-agent-listen-port", str(agent_ports[0]),
                                  "--metrics-export-port", str(agent_ports[1])], tmp_path / "head.log"))  # fmt: skip
        _wait_for_nodes(address, 1)
        nodes.append(_start_node(["--address", address, "--dashboard-agent-listen-port", str(agent_ports[2]),
                                  "--metrics-export-port", str(agent_ports[3])], tmp_path / "node.log"))  # fmt: skip
        _wait_for_nodes(address, 2)
        out = tmp_path / "ray"
        cmd = [sys.executable, "-m", "bevfg", "batch", str(four_sequences), "--out", str(out), "--backend", "ray",
               "--address", address, *OPTIONS, "--no-progress"]  # fmt: skip
        p = subprocess.run(cmd, env=_env(), cwd=REPO, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    finally:
        _stop(nodes)
    assert (out / "summary.txt").read_text() == (tmp_path / "local" / "summary.txt").read_text()
    assert local_table in p.stdout
    for job in jobs:  # every result written here, as the local backend writes it
        mine, theirs = out / job.variant / job.name, tmp_path / "local" / job.variant / job.name
        names = sorted(str(f.relative_to(theirs)) for f in theirs.rglob("*") if f.is_file())
        assert sorted(str(f.relative_to(mine)) for f in mine.rglob("*") if f.is_file()) == names
        assert any(n.startswith("plots/") for n in names) and "report.md" in names
        assert (mine / "raw.txt").read_bytes() == (theirs / "raw.txt").read_bytes()
    assert not list(out.glob("*/.*.tmp-*"))


def test_a_job_whose_sequence_the_node_cannot_see_fails_naming_both(tmp_path):
    from bevfg.pipeline.ray_backend import run_packed

    job = BatchJob("default", str(tmp_path / "elsewhere" / "07"), "07", RunOptions())
    r = run_packed(job)
    assert r["status"] == "failed" and "files" not in r
    assert f"sequence {tmp_path / 'elsewhere' / '07'} is not visible on node {socket.gethostname()}" in r["error"]


class _DriverOnlyRay:
    """Ray's driver calls as run_on_ray makes them, recorded; a task is lost (its node "died" through
    every retry) when its job's name is in ``lost``, and ``wait`` raises KeyboardInterrupt when asked."""

    class exceptions:  # as Ray names its module
        class RayError(Exception):
            pass

    def __init__(self, lost=(), interrupt=False):
        self.lost, self.interrupt = set(lost), interrupt
        self.init_kwargs, self.remote_options, self.cancelled, self.shut = None, None, [], False
        self.jobs = {}

    def is_initialized(self):
        return False

    def init(self, **kwargs):
        self.init_kwargs = kwargs

    def remote(self, **options):
        self.remote_options = options

        def submit(job, threads):
            ref = f"ref-{job.name}"
            self.jobs[ref] = job
            return ref

        return lambda fn: type("Task", (), {"remote": staticmethod(submit)})

    def wait(self, refs, num_returns):
        if self.interrupt:
            raise KeyboardInterrupt
        return refs[:1], refs[1:]

    def get(self, ref):
        job = self.jobs[ref]
        if job.name in self.lost:
            raise self.exceptions.RayError("The node running this task died.\nmore detail")
        files = {"metrics.json": b"{}", "plots/path.png": b"png", "raw.txt": job.name.encode()}
        return {"job": job.key, "status": "done", "metrics": {}, "fps": 1.0, "files": files, "node": "n1"}

    def cancel(self, ref, force):
        self.cancelled.append(ref)

    def shutdown(self):
        self.shut = True


def _jobs(names):
    return [BatchJob("default", f"/data/{n}", n, RunOptions()) for n in names]


def test_driver_connects_without_resources_writes_results_and_reports_lost_tasks(tmp_path, monkeypatch):
    from bevfg.pipeline import ray_backend

    fake = _DriverOnlyRay(lost={"01"})
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setenv("RAY_ADDRESS", "auto")
    results = {}
    ray_backend.run_on_ray(_jobs(["00", "01"]), tmp_path, 4, None, lambda j, r: results.setdefault(j.name, r))
    assert fake.init_kwargs == {"address": "auto", "log_to_driver": False}  # no num_cpus on a cluster
    assert fake.remote_options == {"num_cpus": 1, "max_retries": ray_backend.RETRIES} and fake.shut
    assert (tmp_path / "default" / "00" / "raw.txt").read_text() == "00"
    assert (tmp_path / "default" / "00" / "plots" / "path.png").is_file() and "files" not in results["00"]
    assert results["01"]["status"] == "failed"
    assert results["01"]["error"] == (
        f"lost on the Ray cluster (after {ray_backend.RETRIES} retries): RayError: The node running this task died."
    )
    assert sorted(p.name for p in (tmp_path / "default").iterdir()) == ["00"]  # nothing of the lost job

    monkeypatch.delenv("RAY_ADDRESS")
    local = _DriverOnlyRay()
    monkeypatch.setitem(sys.modules, "ray", local)
    ray_backend.run_on_ray(_jobs(["02"]), tmp_path, 3, None, lambda j, r: None)
    assert local.init_kwargs["num_cpus"] == 3 and "address" not in local.init_kwargs


def test_ctrl_c_cancels_the_pending_tasks(tmp_path, monkeypatch):
    from bevfg.pipeline import ray_backend

    fake = _DriverOnlyRay(interrupt=True)
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(KeyboardInterrupt):
        ray_backend.run_on_ray(_jobs(["00", "01", "02"]), tmp_path, 1, "10.0.0.1:6379", lambda j, r: None)
    assert sorted(fake.cancelled) == ["ref-00", "ref-01", "ref-02"] and fake.shut
    assert not (tmp_path / "default").exists()
