"""torchrun training: two Gloo ranks on the CPU against one process taking the same global batch.

The ranks run the real engine (``torch.distributed.run``, DistributedDataParallel, Gloo) on a tiny
simulated sequence through the GCT, GKP and full phases (the GKP phase leaves the validity decoder
without a gradient) and across an epoch boundary, with jitter and mirroring on;
tests/network/ddp_probe.py records every rank's pairs, gradients and parameters at each step.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from bevfg.config import from_dict
from network.checkpoint import load_checkpoint
from network.train import train
from network.train_config import TrainConfig
from tests.conftest import REPO, TINY_NET
from tests.network.ddp_probe import record_steps

PROBE = REPO / "tests" / "network" / "ddp_probe.py"
STEPS = 4
# Tolerances of two ranks against one process. The sums over 2 + 2 pairs and over 4 round
# differently in float32, and Adam's per-element normalisation turns the rounding of near-zero
# gradient elements into moves of up to lr (1e-4 here), so the runs part slowly (measured on two
# cores: parameters 3.7e-6 apart after step 4, losses 3.5e-6 and gradient norms 1e-5 relative).
GRAD_RTOL = 1e-5  # step 1, same parameters: |g_ddp - g_one|_max / |g_one|_max
PARAM_ATOL = 5e-5  # any step, any parameter
LOSS_RTOL = 1e-4  # logged loss and gradient norm, any step


def _cfg(seq: Path, out: Path, max_steps: int) -> dict:
    return {
        "network": "cpu",
        "network_overrides": [*TINY_NET, "norm=group"],  # batch statistics would differ per rank
        "data": {
            "train": [str(seq)],
            "val": [str(seq)],
            "pairs": {"min_m": 0.5, "max_m": 4.0, "max_gap": 10, "rot_prob": 0.3},
            "pairs_per_epoch": 8,  # batch 4: 2 steps per epoch
            "val_pairs": 4,
            "augment": True,
            "mirror_prob": 0.5,
        },
        "optim": {"batch_size": 4, "lr": 1e-4, "gct_steps": 1, "gkp_steps": 2, "max_steps": max_steps},
        "seed": 7,
        "out": str(out),
        "checkpoint_every": 2,
        "val_every": 0,
        "log_every": 1,
        "threads": 1,
    }


def _log(out: Path) -> list[dict]:
    with open(out / "log.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(tiny_sim_root, tmp_path_factory):
    """Three runs on two ranks (uninterrupted; stopped after step 3; the same command again) and one
    process: {name: recorded arrays} (two-rank runs as (name, rank)) and the runs' directory."""
    tmp = tmp_path_factory.mktemp("ddp")
    seq = tiny_sim_root / "sequences" / "00"
    plan = [
        ["full", _cfg(seq, tmp / "full", STEPS)],
        ["cut", _cfg(seq, tmp / "cut", STEPS - 1)],  # stops in its second epoch
        ["resumed", _cfg(seq, tmp / "cut", STEPS)],  # resumes at step 3
    ]
    (tmp / "runs.json").write_text(json.dumps(plan))
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    p = subprocess.run([*cmd, str(PROBE), str(tmp / "runs.json"), str(tmp)], env=env, cwd=REPO,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-6000:]
    rec = {(n, r): dict(np.load(tmp / f"{n}_rank{r}.npz")) for n, _ in plan for r in (0, 1)}
    log = {"rows": [], "params": [], "grads": []}
    restore = record_steps(log)
    try:
        train(from_dict(TrainConfig, _cfg(seq, tmp / "single", STEPS)), progress=False)
    finally:
        restore()
    rec["single"] = {k: np.array(v) for k, v in log.items()}
    return rec, tmp


@pytest.mark.slow
def test_ranks_hold_identical_parameters_after_every_step_and_shard_without_duplicates(runs):
    rec, _ = runs
    for name, steps in (("full", STEPS), ("cut", STEPS - 1), ("resumed", 1)):
        a, b = rec[name, 0], rec[name, 1]
        assert a["params"].shape[0] == b["params"].shape[0] == steps
        np.testing.assert_array_equal(a["params"], b["params"], err_msg=name)
    one, r0, r1 = rec["single"]["rows"], rec["full", 0]["rows"], rec["full", 1]["rows"]
    assert r0.shape == r1.shape == (STEPS, 2, 3)  # 4 pairs a step, 2 per rank
    np.testing.assert_array_equal(one[:, 0::2], r0)  # together exactly the one process's batch
    np.testing.assert_array_equal(one[:, 1::2], r1)


@pytest.mark.slow
def test_two_ranks_equal_one_process_with_the_same_global_batch(runs):
    rec, tmp = runs
    one, ddp = rec["single"], rec["full", 0]
    np.testing.assert_array_equal(np.isnan(one["grads"]), np.isnan(ddp["grads"]))  # the same unused parameters
    assert np.isnan(ddp["grads"][:2]).any() and not np.isnan(ddp["grads"][2:]).any()  # GKP: validity idle
    g1, g2 = np.nan_to_num(one["grads"][0]), np.nan_to_num(ddp["grads"][0])
    assert np.abs(g1 - g2).max() <= GRAD_RTOL * np.abs(g1).max()
    diff = np.abs(one["params"] - ddp["params"]).max(axis=1)
    assert diff.max() < PARAM_ATOL, f"largest parameter difference per step: {diff}"
    single, full = _log(tmp / "single"), _log(tmp / "full")
    assert len(full) == STEPS  # rank 0 alone writes the log
    assert [r["gct"] + r["gkp"] for r in full] == ["11", "01", "00", "00"]
    for s, f in zip(single, full, strict=True):
        for k in ("loss", "grad_norm"):
            assert float(f[k]) == pytest.approx(float(s[k]), rel=LOSS_RTOL), (f["step"], k)


@pytest.mark.slow
def test_interrupted_two_rank_run_resumes_exactly(runs):
    rec, tmp = runs
    full = rec["full", 0]["params"]
    np.testing.assert_array_equal(rec["cut", 0]["params"], full[: STEPS - 1])
    np.testing.assert_array_equal(rec["resumed", 0]["params"], full[STEPS - 1 :])
    a, b = load_checkpoint(tmp / "full" / "final.ckpt"), load_checkpoint(tmp / "cut" / "final.ckpt")
    assert a["state"]["step"] == b["state"]["step"] == STEPS
    assert a["optimizer"]["state"].keys() == b["optimizer"]["state"].keys()
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert [r["loss"] for r in _log(tmp / "cut")] == [r["loss"] for r in _log(tmp / "full")]


def test_a_shard_of_a_batch_is_jittered_as_in_the_whole_batch(tiny_sim_root):
    from network.config import load_network_config
    from network.dataset import FrameStore, open_training_sequences, photometric_jitter

    net_cfg = load_network_config("cpu", TINY_NET)
    seqs = open_training_sequences([str(tiny_sim_root / "sequences" / "00")], "data.train")
    store = FrameStore(seqs, net_cfg, augment=True, seed=3)
    rows = np.array([[0, 1, 3], [0, 4, 6], [0, 7, 9], [0, 10, 12]])
    whole = store.batch(rows, augment_seed=(2, 8), device="cpu")
    for index in ([0, 2], [1, 3], [3]):
        part = store.batch(rows[index], augment_seed=(2, 8), device="cpu", index=index, size=4)
        for w, p in zip(whole, part, strict=True):
            assert torch.equal(w[index], p)
    # The whole batch: one generator, frames i of every pair, then frames j (the jitter as it always was).
    rng = np.random.default_rng([3, 2, 8])
    first = photometric_jitter(store.frame(0, 1), rng)
    np.testing.assert_array_equal(whole[0][0].numpy(), first.transpose(2, 0, 1))
