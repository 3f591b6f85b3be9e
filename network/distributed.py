"""Data-parallel training under ``torchrun``: the process group, each rank's shard of a batch,
and a DistributedDataParallel wrapper per training phase.

A phase (GCT on or off, GKP on or off) can leave parameters without a gradient: while GKP
holds the validity weights at 1 the validity decoder is not used, and the regression head
uses neither keypoint decoder. DistributedDataParallel without ``find_unused_parameters``
then waits forever for their gradients (it fails at the next step); with it, it walks the
autograd graph at every step. :class:`PhaseDDP` instead learns each phase's unused
parameters from the phase's first step (run on the plain model, its gradients averaged
across ranks by hand) and wraps the model for the rest of the phase with those parameters
left out of the reduction, so later steps reduce exactly the parameters that have gradients
and walk nothing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from bevfg.errors import BevfgError, ConfigError

__all__ = ["PhaseDDP", "Process", "mean_over_ranks", "shard", "start_process"]


@dataclass(frozen=True)
class Process:
    """This process's share of the run: the number of ranks, its rank and its device."""

    world: int
    rank: int
    device: torch.device

    @property
    def main(self) -> bool:
        """Rank 0 writes the run's files."""
        return self.rank == 0


def start_process(device: str = "auto", threads: int = 0) -> Process:
    """Join the process group under ``torchrun`` (``WORLD_SIZE`` > 1), pick the device, set the threads.

    NCCL when CUDA is there, else Gloo (CPU). ``device`` "auto" takes ``cuda:LOCAL_RANK`` or the CPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if device == "auto":
        dev = torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    else:
        dev = torch.device(device)
    if threads:
        torch.set_num_threads(threads)
    return Process(world, rank, dev)


def check_batch_fits(batch_size: int, proc: Process) -> None:
    """Raise ConfigError unless every rank gets the same number of pairs of each batch."""
    if batch_size % proc.world:
        raise ConfigError(
            f"optim.batch_size {batch_size} does not split evenly over {proc.world} ranks: "
            f"use a multiple of {proc.world} (the batch size counts the pairs of all ranks together)"
        )


def shard(n: int, proc: Process) -> np.ndarray:
    """Positions (n / world,) of this rank's pairs in a batch of ``n``: every world-th from the rank's own.

    The ranks' shards are disjoint and together cover the batch.
    """
    return np.arange(proc.rank, n, proc.world)


def mean_over_ranks(values: dict[str, float], proc: Process) -> dict[str, float]:
    """The mean over ranks of each value (every rank passes the same keys in the same order)."""
    if proc.world == 1 or not values:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=proc.device)
    dist.all_reduce(t)
    return dict(zip(values, (t / proc.world).tolist(), strict=True))


class PhaseDDP:
    """The module a training step runs, per phase: the plain model on one rank; under torchrun a
    DistributedDataParallel wrapper that leaves out the phase's unused parameters.

    Per step: ``module = ddp.module_for(phase)``, forward and backward through it, then
    ``ddp.after_backward()``; the gradients are then the mean over ranks, as DDP makes them.
    """

    def __init__(self, model: torch.nn.Module, proc: Process):
        self.model, self.proc = model, proc
        self.phase = None
        self.wrapper: DistributedDataParallel | None = None
        self.unused: list[tuple[str, torch.nn.Parameter]] = []

    def module_for(self, phase: tuple) -> torch.nn.Module:
        """The module to run a step of ``phase`` through (the plain model on the phase's first step)."""
        if phase != self.phase:
            self.phase, self.wrapper, self.unused = phase, None, []
        return self.wrapper or self.model

    def after_backward(self) -> None:
        """After a phase's first step: average its gradients by hand, learn its unused parameters and
        wrap the model without them. After later steps: check that those parameters stayed unused."""
        if self.proc.world == 1:
            return
        if self.wrapper is not None:
            for name, p in self.unused:
                if p.grad is not None:
                    raise BevfgError(
                        f"parameter {name} had no gradient in the first step of training phase {self.phase} "
                        "but has one now: the phase's graph changed between steps"
                    )
            return
        named = [(n, p) for n, p in self.model.named_parameters() if p.requires_grad]
        unused = [n for n, p in named if p.grad is None]
        everyone: list = [None] * self.proc.world
        dist.all_gather_object(everyone, unused)
        if any(u != unused for u in everyone):
            raise BevfgError(f"the ranks disagree on which parameters training phase {self.phase} uses: {everyone}")
        for _, p in named:
            if p.grad is not None:
                dist.all_reduce(p.grad)
                p.grad.div_(self.proc.world)
        DistributedDataParallel._set_params_and_buffers_to_ignore_for_model(self.model, unused)
        dev = self.proc.device
        self.wrapper = DistributedDataParallel(self.model, device_ids=[dev.index] if dev.type == "cuda" else None)
        self.unused = [(n, p) for n, p in named if n in set(unused)]
