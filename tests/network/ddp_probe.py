"""Run under ``torchrun`` by tests/network/test_ddp.py: trains the runs a JSON file lists and records,
on every rank, each step's pairs and the parameters after the step.

    torchrun --standalone --nproc_per_node 2 tests/network/ddp_probe.py RUNS.json RECORD_DIR

RUNS.json: a list of [name, TrainConfig dict]; each run writes RECORD_DIR/<name>_rank<r>.npz with
``rows`` (steps, pairs, 3) this rank's pairs, ``params`` (steps, P) float64 its parameters after each
step and ``grads`` (steps, P) the gradients the step applied (averaged over ranks, clipped; NaN where a
parameter had none).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from bevfg.config import from_dict
from network import train as train_mod
from network.train import train
from network.train_config import TrainConfig


def flat_params(model: torch.nn.Module) -> np.ndarray:
    """Every parameter, flattened into one float64 vector (named_parameters order)."""
    return torch.cat([p.detach().double().flatten() for p in model.parameters()]).numpy()


def flat_grads(model: torch.nn.Module) -> np.ndarray:
    """Every parameter's gradient, flattened into one float64 vector; NaN for a parameter without one."""
    return torch.cat(
        [(p.grad.double() if p.grad is not None else torch.full_like(p, torch.nan, dtype=torch.float64)).flatten()
         for p in model.parameters()]
    ).numpy()  # fmt: skip


def record_steps(log: dict):
    """Wrap ``_Trainer.step`` and ``_Trainer._inputs`` to append each step's shard and parameters to ``log``."""
    step, inputs = train_mod._Trainer.step, train_mod._Trainer._inputs

    def _inputs(self, batch, b):
        log["rows"].append(batch[train_mod.shard(len(batch), self.proc)])
        return inputs(self, batch, b)

    def _step(self, batch, b):
        out = step(self, batch, b)
        log["params"].append(flat_params(self.model))
        log["grads"].append(flat_grads(self.model))  # kept until the next step's zero_grad
        return out

    train_mod._Trainer.step, train_mod._Trainer._inputs = _step, _inputs
    return lambda: setattr(train_mod._Trainer, "step", step) or setattr(train_mod._Trainer, "_inputs", inputs)


def main(runs_json: str, record_dir: str) -> None:
    for name, cfg_dict in json.loads(Path(runs_json).read_text()):
        log = {"rows": [], "params": [], "grads": []}
        restore = record_steps(log)
        try:
            train(from_dict(TrainConfig, cfg_dict), progress=False)
        finally:
            restore()
        rank = torch.distributed.get_rank() if torch.distributed.is_initialized() else 0
        np.savez(Path(record_dir) / f"{name}_rank{rank}.npz", **{k: np.array(v) for k, v in log.items()})


if __name__ == "__main__":
    main(*sys.argv[1:])
