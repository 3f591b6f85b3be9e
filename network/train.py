"""Training of the BEV-DWPVO front end (paper Sec. III-E; docs/training.md).

``train(cfg)`` runs the whole loop: pair sampling per epoch (:mod:`network.pairs`),
the pose loss with alpha = 10, the GKP / GCT schedules counted in optimiser steps and
checked every step, Adam with exponential decay per epoch, gradient clipping,
checkpoints every N steps and at the end, exact resume (model, optimiser, scheduler,
sampler position, step counters, RNG), a CSV log of losses and validation metrics, and
the resolved config saved with the run. On CUDA it uses bf16 autocast; under
``torchrun`` it trains with DistributedDataParallel (:mod:`network.distributed`): each
rank takes a disjoint shard of every batch (``optim.batch_size`` counts all ranks' pairs),
jittered and mirrored as one process would jitter and mirror those pairs, the gradients averaged,
and rank 0 alone validates and writes the logs and checkpoints; resume works the same.

The run's settings are :class:`network.train_config.TrainConfig`; checkpoints, resume and
fine-tuning live in :mod:`network.checkpoint`; the losses in :mod:`network.losses`.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from bevfg.config import save_config
from bevfg.errors import ConfigError
from bevfg.progress import progress_bar
from network.checkpoint import TrainState, build_model, init_from_checkpoint, resume_from_checkpoint, save_checkpoint
from network.config import NetworkConfig, load_network_config
from network.dataset import FrameStore, input_camera, open_training_sequences
from network.distributed import PhaseDDP, Process, check_batch_fits, mean_over_ranks, shard, start_process
from network.labels import PseudoTargets
from network.losses import attitude_loss, depth_ce, match_ce, match_loss, pose_loss
from network.mirror import check_mirror_symmetric, mirror_batch, mirror_flags
from network.pairs import PairPools, build_pools, pair_targets, sample_epoch
from network.realval import format_rows, open_real_clips, validate_real
from network.regress import regress_nll
from network.se2 import se2_xyt
from network.train_config import TrainConfig, check_network_fits, check_train_config

__all__ = ["TrainingData", "open_training_data", "train", "validate"]


# ----------------------------------------------------------------------------- process and data


@dataclass(frozen=True)
class TrainingData:
    """A run's sequences, frame stores and candidate pairs, and the fixed validation pairs.

    ``val_pairs`` (V, 3) rows (sequence, i, j) and ``val_targets`` (V, 3, 3) their true ``T_ij``;
    the validation fields are None when the run has no validation sequences. ``pseudo``: pair
    targets and weights that take the place of the training sequences' ground truth (None: train
    on the ground truth, every pair of weight 1).
    """

    train_seqs: list
    val_seqs: list
    store: FrameStore
    pools: list[PairPools]  # one per training sequence
    val_store: FrameStore | None
    val_pairs: np.ndarray | None
    val_targets: np.ndarray | None
    pseudo: PseudoTargets | None = None
    seq_weights: np.ndarray | None = None  # (S,) sampling weight per training sequence (data.weights), or None
    real_clips: list = ()  # network.realval.RealClip per data.real_val clip

    def _poses(self, s: int) -> np.ndarray:
        """(N, 3, 3) the trajectory the pair targets of training sequence ``s`` come from."""
        seq = self.train_seqs[s]
        return seq.gt_se2 if self.pseudo is None else self.pseudo.of(seq).poses

    def targets(self, rows: np.ndarray) -> np.ndarray:
        """Target ``T_ij`` (B, 3, 3) of training pairs ``rows`` (B, 3) (sequence, i, j)."""
        return np.concatenate([pair_targets(self._poses(s), np.array([[i, j]])) for s, i, j in rows])

    def weights(self, rows: np.ndarray) -> np.ndarray | None:
        """Pose-loss weights (B,) of training pairs ``rows`` (B, 3); None without pseudo-labels."""
        if self.pseudo is None:
            return None
        return np.array([self.pseudo.of(self.train_seqs[s]).pair_weights(np.array([[i, j]]))[0] for s, i, j in rows])

    def roots(self) -> dict:
        """The sequence directories, as a checkpoint stores them."""
        return {"train": [str(s.root) for s in self.train_seqs], "val": [str(s.root) for s in self.val_seqs]}


def check_same_data(last: Path, roots: dict) -> None:
    """Refuse to resume the checkpoint ``last`` on other sequences than it was trained on.

    A config whose ``data`` lists globs (``sequences/4?``) matches more sequences once more are
    rendered; resuming on those would not continue the run that was interrupted.
    """
    if not last.exists():
        return
    from network.checkpoint import load_checkpoint

    before = load_checkpoint(last, map_location="cpu").get("data") or {}
    for part in ("train", "val"):
        old, new = set(before.get(part, [])), set(roots.get(part, []))
        if part in before and old != new:
            added, gone = sorted(new - old), sorted(old - new)
            raise ConfigError(
                f"{last}: the run was trained on {len(old)} {part} sequences and the config now gives "
                f"{len(new)} (added: {added[:3]}{' ...' if len(added) > 3 else ''}; missing: "
                f"{gone[:3]}{' ...' if len(gone) > 3 else ''}); resuming would train on other data. "
                "List the sequences the run started with, or start afresh (`bevfg train --fresh`)."
            )


def open_training_data(cfg: TrainConfig, net_cfg: NetworkConfig, pseudo: PseudoTargets | None = None) -> TrainingData:
    """Open the sequences of ``cfg.data``, build the pair pools and draw the validation pairs.

    With ``pseudo`` the training sequences need no ground truth: the pools come from their
    pseudo trajectories, less the pairs of weight 0.
    """
    from bevfg.data import open_sequence

    train_seqs, weights = _open_weighted(cfg, need_gt=pseudo is None)
    val_seqs = open_training_sequences(cfg.data.val, "data.val") if cfg.data.val else []
    camera = input_camera(open_sequence(cfg.data.camera).camera, net_cfg) if cfg.data.camera else None
    store = FrameStore(train_seqs, net_cfg, augment=cfg.data.augment, seed=cfg.seed, camera=camera)
    if cfg.optim.depth_weight > 0:
        store.require_depth()
    if cfg.data.mirror_prob > 0:
        check_mirror_symmetric(store.camera, f"data.mirror_prob {cfg.data.mirror_prob} ({train_seqs[0].root})")
    if pseudo is None:
        pools = [build_pools(s.gt_se2, cfg.data.pairs) for s in train_seqs]
    else:
        pools = [pseudo.of(s).restrict(build_pools(pseudo.of(s).poses, cfg.data.pairs)) for s in train_seqs]
    if weights is not None:  # an entry's weight over its sequences in proportion to their pairs
        n = np.array([len(p.translation) + len(p.rotation) for p in pools], dtype=np.float64)
        weights = np.concatenate([w * n[e] / max(n[e].sum(), 1.0) for w, e in weights])
    val_store = FrameStore(val_seqs, net_cfg, augment=False, seed=cfg.seed, camera=store.camera) if val_seqs else None
    val_pairs = val_targets = None
    if val_store is not None:
        val_pools = [build_pools(s.gt_se2, cfg.data.pairs) for s in val_seqs]
        val_pairs = sample_epoch(val_pools, cfg.data.val_pairs, cfg.data.pairs, cfg.seed + 7919, 0)
        val_targets = np.concatenate([pair_targets(val_seqs[s].gt_se2, np.array([[i, j]])) for s, i, j in val_pairs])
    real = []
    if cfg.data.real_val:
        real = open_real_clips(cfg.data.real_val, net_cfg, cfg.data.real_val_gaps, cfg.data.real_val_frames,
                               cfg.use_valid)  # fmt: skip
    return TrainingData(train_seqs, val_seqs, store, pools, val_store, val_pairs, val_targets, pseudo, weights, real)


def _open_weighted(cfg: TrainConfig, need_gt: bool = True) -> tuple[list, list | None]:
    """The training sequences and, with ``data.weights``, (weight, index array) per entry (else None)."""
    if not cfg.data.weights:
        return open_training_sequences(cfg.data.train, "data.train", need_gt=need_gt), None
    seqs, entries = [], []
    for spec, w in zip(cfg.data.train, cfg.data.weights, strict=True):
        part = open_training_sequences([spec], "data.train", need_gt=need_gt)
        entries.append((float(w), np.arange(len(seqs), len(seqs) + len(part))))
        seqs += part
    return seqs, entries


def _save_run_files(out: Path, cfg: TrainConfig, net_cfg: NetworkConfig, pools: list[PairPools]) -> None:
    """The resolved configs and the pair pools, saved beside the run's checkpoints."""
    save_config(cfg, out / "config.yaml")
    save_config(net_cfg, out / "network.yaml")
    np.savez(
        out / "pairs_pools.npz",
        **{f"{k}_{n}": getattr(p, k) for n, p in enumerate(pools) for k in ("translation", "rotation", "static")},
    )


# ----------------------------------------------------------------------------- validation


@torch.no_grad()
def validate(model, store: FrameStore, pairs: np.ndarray, targets: np.ndarray, device, batch: int = 8) -> dict:
    """Per-pair errors on held-out pairs: translation error in % of the true step, yaw error."""
    model.eval()
    t_err, t_len, r_err = [], [], []
    for b in range(0, len(pairs), batch):
        rows = pairs[b : b + batch]
        img_i, img_j = store.batch(rows, augment_seed=None, device=device)
        att = store.attitude_batch(rows, device) if model.cfg.attitude == "given" else None  # learned: its own
        est = model(img_i, img_j, attitude=att).T_ij.double().cpu().numpy()
        gt = targets[b : b + batch]
        dt = est[:, :2, 2] - gt[:, :2, 2]
        t_err.append(np.linalg.norm(dt, axis=1))
        t_len.append(np.linalg.norm(gt[:, :2, 2], axis=1))
        d_yaw = np.arctan2(est[:, 1, 0], est[:, 0, 0]) - np.arctan2(gt[:, 1, 0], gt[:, 0, 0])
        r_err.append(np.abs(np.angle(np.exp(1j * d_yaw))))
    t_err, t_len, r_err = map(np.concatenate, (t_err, t_len, r_err))
    moving = t_len > 0.1
    model.train()
    return {
        "val_trans_err_m": float(t_err.mean()),
        "val_trans_err_pct": float(100 * np.sum(t_err[moving]) / max(np.sum(t_len[moving]), 1e-9)),
        "val_yaw_err_deg": float(np.rad2deg(r_err.mean())),
    }


# ----------------------------------------------------------------------------- training


class _CsvLog:
    """Rows appended to a CSV file (the header from the first row, or the file's own on resume)."""

    def __init__(self, path: Path, enabled: bool):
        self.path, self.enabled, self.fields = path, enabled, None

    def keep_until(self, step: int) -> int:
        """Drop the rows logged after optimiser step ``step`` (work a killed run did past its last
        checkpoint, which the resumed run repeats; every row when it starts afresh at 0). Returns
        how many were dropped."""
        if not self.enabled or not self.path.exists():
            return 0
        with open(self.path, newline="") as f:
            rows = list(csv.reader(f))
        if not rows or "step" not in rows[0]:
            return 0
        k = rows[0].index("step")
        keep = [r for r in rows[1:] if len(r) > k and r[k].isdigit() and int(r[k]) <= step]
        dropped = len(rows) - 1 - len(keep)
        if dropped:
            tmp = self.path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as f:
                csv.writer(f).writerows([rows[0], *keep])
            tmp.replace(self.path)
        return dropped

    def write(self, row: dict) -> None:
        if not self.enabled:
            return
        new = not self.path.exists()
        if self.fields is None:
            self.fields = list(row) if new else next(csv.reader(open(self.path)))
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)


class _Trainer:
    """One training run: the model, optimiser, schedule and loop state, and the loop over them."""

    def __init__(self, cfg: TrainConfig, net_cfg: NetworkConfig, proc: Process, data: TrainingData, resume: bool):
        self.cfg, self.net_cfg, self.proc, self.data = cfg, net_cfg, proc, data
        self.out = Path(cfg.out)
        self.last = self.out / "last.ckpt"
        self.model = build_model(net_cfg, data.store.camera).to(proc.device)
        self.model.use_valid = cfg.use_valid  # validation and exports match as the training does
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
        self.sched = torch.optim.lr_scheduler.ExponentialLR(self.opt, gamma=cfg.optim.lr_decay)
        self.state = self._restore(resume)
        self.ddp = PhaseDDP(self.model, proc)
        self.use_amp = cfg.amp and proc.device.type == "cuda"
        self.log = _CsvLog(self.out / "log.csv", proc.main)
        self.val_log = _CsvLog(self.out / "val.csv", proc.main)
        self.real_log = _CsvLog(self.out / "real_val.csv", proc.main)
        for log in (self.log, self.val_log, self.real_log):
            log.keep_until(self.state.step)
        self.batch = cfg.optim.batch_size
        self.n_epoch = cfg.data.pairs_per_epoch - cfg.data.pairs_per_epoch % self.batch  # pairs per epoch
        self.total = cfg.optim.epochs * (self.n_epoch // self.batch)  # optimiser steps of the run
        if cfg.optim.max_steps is not None:
            self.total = min(self.total, cfg.optim.max_steps)
        self.budget_s = cfg.optim.time_budget_min * 60 if cfg.optim.time_budget_min else math.inf
        self.metrics: dict = {}  # the last validation's

    def _restore(self, resume: bool) -> TrainState:
        """Resume from ``last.ckpt`` if asked and there, else fine-tune from ``init_from`` if set, else start."""
        cfg, main = self.cfg, self.proc.main
        if resume and self.last.exists():
            state = resume_from_checkpoint(self.last, self.model, self.opt, self.sched, self.proc.device)
            if main:
                print(f"resuming {self.last} at step {state.step} (epoch {state.epoch}, pair {state.pos})")
            return state
        if cfg.init_from:  # weights only; optimiser, schedule and counters start fresh
            init_from_checkpoint(self.model, self.net_cfg, cfg.init_from, self.proc.device, verbose=main)
        return TrainState()

    def done(self) -> bool:
        """Whether the run has taken its steps or spent its time budget."""
        return self.state.step >= self.total or self.state.train_seconds >= self.budget_s

    def save(self, path: Path) -> None:
        """Checkpoint the run to ``path`` (rank 0 only)."""
        if self.proc.main:
            save_checkpoint(path, cfg=self.cfg, net_cfg=self.net_cfg, camera=self.data.store.camera,
                            model=self.model, opt=self.opt, sched=self.sched, state=self.state,
                            metrics=self.metrics, data=self.data.roots())  # fmt: skip

    def validate(self) -> dict:
        """Score the validation pairs and the real clips, log their rows (rank 0; {} on the others and without
        validation data)."""
        d = self.data
        if not self.proc.main:
            return {}
        m = {}
        if d.val_store is not None:
            m = validate(self.model, d.val_store, d.val_pairs, d.val_targets, self.proc.device)
            m.update(step=self.state.step, epoch=self.state.epoch, train_seconds=round(self.state.train_seconds, 1))
            self.val_log.write(m)
        return {**m, **self.validate_real()}

    def validate_real(self) -> dict:
        """Score the real clips (``data.real_val``), log their rows to real_val.csv; their figures by name."""
        d, state = self.data, self.state
        if not d.real_clips or not self.proc.main:
            return {}
        rows = validate_real(self.model, d.real_clips, self.cfg.data.real_val_gaps, self.proc.device)
        when = {"step": state.step, "epoch": state.epoch, "train_seconds": round(state.train_seconds, 1)}
        for r in rows:
            self.real_log.write({**when, **r})
        print(f"real clips at step {state.step}:\n{format_rows(rows)}", flush=True)
        return {f"real_{r['clip']}_g{r['gap']}_{k}": r[k] for r in rows for k in ("scale_ratio", "step_err_pct")}

    def _inputs(self, batch: np.ndarray, b: int) -> tuple:
        """This rank's share of the batch ``batch`` (B, 3) at ``b``: images (b, 3, H, W) x 2, target steps
        (b, 3, 3), attitude (2b, 2), depth targets and pose-loss weights (b,), or None (b = B / ranks pairs)."""
        cfg, store, dev, epoch = self.cfg, self.data.store, self.proc.device, self.state.epoch
        index = shard(len(batch), self.proc)
        rows = batch[index]
        targets = self.data.targets(rows)
        img_i, img_j = store.batch(rows, augment_seed=(epoch, b), device=dev, index=index, size=len(batch))
        T_gt = torch.as_tensor(targets, dtype=torch.float32, device=dev)
        att_source = "true" if self.data.pseudo is None else self.data.pseudo.attitude_source
        att = store.attitude_batch(rows, dev, source=att_source) if self.net_cfg.attitude != "none" else None
        depth = store.depth_batch(rows, dev) if cfg.optim.depth_weight > 0 else None
        flip = mirror_flags(len(batch), cfg.data.mirror_prob, (cfg.seed, 1361, 0, epoch, b))[index]
        if flip.any():
            img_i, img_j, T_gt, att, depth = mirror_batch(flip, img_i, img_j, T_gt, att, depth)
        w = self.data.weights(rows)
        w = None if w is None else torch.as_tensor(w, dtype=torch.float32, device=dev)
        return img_i, img_j, T_gt, att, depth, w

    def _loss(self, est, T_gt, att, depth, w=None) -> tuple[torch.Tensor, dict]:
        """The pose loss (a mean weighted by ``w`` (B,) when given) plus each supervision the config
        weights (its parts by name, for the log)."""
        o = self.cfg.optim
        loss, parts = pose_loss(est.T_ij.float(), T_gt, alpha=o.alpha, weight=w)
        if o.match_weight > 0:
            parts["match"] = match_loss(est, T_gt, self.net_cfg)
            loss = loss + o.match_weight * parts["match"]
        if est.log_var is not None:  # regress head: fit its log-variances (no gradient to the pose)
            parts["nll"] = regress_nll(se2_xyt(est.T_ij.float()), est.log_var.float(), se2_xyt(T_gt))
            loss = loss + parts["nll"]
        if o.match_ce_weight > 0:
            parts["match_ce"] = match_ce(est, T_gt, self.model)
            loss = loss + o.match_ce_weight * parts["match_ce"]
        if o.depth_weight > 0:
            parts["depth_ce"] = depth_ce(est.depth, depth)
            loss = loss + o.depth_weight * parts["depth_ce"]
        if o.attitude_weight > 0:
            parts["attitude"] = attitude_loss(est.attitude.float(), att)
            loss = loss + o.attitude_weight * parts["attitude"]
        return loss, parts

    def step(self, batch: np.ndarray, b: int) -> tuple[dict, float]:
        """One optimiser step on the batch ``batch`` (B, 3) at ``b`` (this rank takes its shard): log row, seconds."""
        cfg, state = self.cfg, self.state
        t0 = time.perf_counter()
        img_i, img_j, T_gt, att, depth, w = self._inputs(batch, b)
        gct = state.step < cfg.optim.gct_steps
        use_valid = cfg.use_valid and state.step >= cfg.optim.gkp_steps
        module = self.ddp.module_for((gct, use_valid))
        with torch.autocast(self.proc.device.type, dtype=torch.bfloat16, enabled=self.use_amp):
            est = module(img_i, img_j, R_ij_gt=T_gt[:, :2, :2] if gct else None, use_valid=use_valid,
                         return_depth=cfg.optim.depth_weight > 0, attitude=att)  # fmt: skip
        loss, parts = self._loss(est, T_gt, att, depth, w)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.ddp.after_backward()  # gradients: the mean over ranks
        gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.optim.grad_clip)
        self.opt.step()
        dt = time.perf_counter() - t0
        state.step += 1
        state.pos = b + self.batch
        state.train_seconds += dt
        state.pairs_seen += self.batch
        losses = mean_over_ranks({"loss": float(loss.detach()), **{k: float(v.detach()) for k, v in parts.items()}},
                                 self.proc)  # fmt: skip
        row = {
            "step": state.step,
            "epoch": state.epoch,
            **losses,
            "grad_norm": float(gnorm),
            "lr": self.opt.param_groups[0]["lr"],
            "gkp": int(not use_valid),
            "gct": int(gct),
            "pairs_per_s": round(self.batch / dt, 3),
            "train_seconds": round(state.train_seconds, 1),
        }
        return row, dt

    def run_epoch(self, bar) -> bool:
        """The rest of the current epoch's batches; True when the run stopped inside it."""
        cfg, state, B = self.cfg, self.state, self.batch
        pairs = sample_epoch(
            self.data.pools, self.n_epoch, cfg.data.pairs, cfg.seed, state.epoch, self.data.seq_weights
        )
        for b in range(state.pos, self.n_epoch, B):
            row, dt = self.step(pairs[b : b + B], b)
            if state.step % cfg.log_every == 0 or state.step == 1:
                self.log.write(row)
            bar.update(1)
            bar.set_postfix(loss=f"{row['loss']:.3f}", pairs_s=f"{B / dt:.1f}", epoch=state.epoch)
            stop = self.done()
            if cfg.val_every and state.step % cfg.val_every == 0:
                self.metrics = self.validate()
            if state.step % cfg.checkpoint_every == 0 or stop:
                self.save(self.last)
            if stop:
                return True
        return False


def train(cfg: TrainConfig, resume: bool = True, progress: bool = True, pseudo: PseudoTargets | None = None) -> Path:
    """Train (or resume) a run. Returns the path of the final checkpoint.

    ``pseudo``: pair targets and weights in place of the training sequences' ground truth
    (:mod:`network.labels`; ``bevfg adapt``).
    """
    check_train_config(cfg)
    proc = start_process(cfg.device, cfg.threads)
    check_batch_fits(cfg.optim.batch_size, proc)
    out = Path(cfg.out)
    if proc.main:
        out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    net_cfg = load_network_config(cfg.network, cfg.network_overrides)
    check_network_fits(cfg, net_cfg)
    data = open_training_data(cfg, net_cfg, pseudo)
    if resume:
        check_same_data(out / "last.ckpt", data.roots())
    if proc.main:
        _save_run_files(out, cfg, net_cfg, data.pools)
    run = _Trainer(cfg, net_cfg, proc, data, resume)
    bar = progress_bar(
        total=run.total, initial=run.state.step, disable=not (progress and proc.main), desc="train", unit="step"
    )
    run.model.train()
    while not run.done():
        if run.run_epoch(bar):
            break
        run.state.epoch += 1
        run.state.pos = 0
        run.sched.step()
    bar.close()
    run.metrics = run.validate() or run.metrics
    run.save(run.last)
    run.save(out / "final.ckpt")
    if proc.world > 1:
        torch.distributed.barrier()
    return out / "final.ckpt"
