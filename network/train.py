"""Training of the BEV-DWPVO front end (paper Sec. III-D, METHOD.md §2.7–2.9).

``train(cfg)`` runs the whole loop: pair sampling per epoch (:mod:`network.pairs`),
the pose loss with alpha = 10, the GKP / GCT schedules counted in optimiser steps and
checked every step, Adam with exponential decay per epoch, gradient clipping,
checkpoints every N steps and at the end, exact resume (model, optimiser, scheduler,
sampler position, step counters, RNG), a CSV log of losses and validation metrics, and
the resolved config saved with the run. On CUDA it uses bf16 autocast; under
``torchrun`` it trains with DistributedDataParallel (each rank takes a shard of every
batch; rank 0 writes the files), so the same command scales from a laptop to a cluster.
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from bevfg.config import apply_overrides, from_dict, load_config, save_config, to_dict
from bevfg.errors import BevfgError, ConfigError
from network.config import NetworkConfig, load_network_config
from network.dataset import FrameStore, open_training_sequences
from network.losses import attitude_loss, depth_ce, pose_loss, se2_theta
from network.mirror import check_mirror_symmetric, mirror_batch, mirror_flags
from network.model import BEVOdometryNet
from network.pairs import PairConfig, build_pools, pair_targets, sample_epoch
from network.regress import regress_nll

CHECKPOINT_FORMAT = "bevfg-checkpoint-1"


@dataclass(frozen=True)
class DataConfig:
    train: tuple[str, ...] = ("data/sim/train",)  # dataset roots or sequence directories
    val: tuple[str, ...] = ("data/sim/val",)
    pairs: PairConfig = field(default_factory=PairConfig)
    pairs_per_epoch: int = 2000  # pairs drawn per epoch (the lr decays once per epoch)
    val_pairs: int = 128  # held-out pairs scored at each validation
    val_stride: int = 3  # frames between the frames of the chained validation trajectory
    augment: bool = True  # photometric jitter (brightness, contrast, gamma, noise)
    # Share of training pairs shown mirrored left-right (network.mirror: both images flipped,
    # the motion (x, -y, -θ), the roll negated); needs a camera that is its own mirror image.
    mirror_prob: float = 0.0


@dataclass(frozen=True)
class OptimConfig:
    batch_size: int = 8  # pairs per optimiser step (over all ranks)
    lr: float = 1e-4  # Adam learning rate (paper)
    weight_decay: float = 1e-4  # paper
    lr_decay: float = 0.95  # exponential decay per epoch (paper)
    grad_clip: float = 5.0  # max gradient norm
    epochs: int = 50  # paper
    max_steps: int | None = None  # stop after this many optimiser steps
    time_budget_min: float | None = None  # stop after this much wall-clock training time
    alpha: float = 10.0  # rotation weight of the loss (paper)
    gkp_steps: int = 0  # GKP: W_valid = 1 for the first N steps
    gct_steps: int = 0  # GCT: translation from the GT rotation for the first N steps
    # Match supervision (a lever beyond the paper's pose-only loss, 0 = off): Huber distance,
    # in metres, between each keypoint's soft match and where the true motion puts it.
    match_weight: float = 0.0
    # Match cross-entropy (0 = off): -log of each keypoint's match probability at its true
    # position; unlike the distance it keeps a strong gradient when the softmax is saturated.
    match_ce_weight: float = 0.0
    # Depth supervision (BEVDepth-style, 0 = off): cross-entropy of each frustum cell's depth
    # distribution against the depth bin of the sequence's depth_2/ maps (the simulator's rendered
    # depth; no reader projects LiDAR into such maps yet).
    depth_weight: float = 0.0
    # Attitude head (network attitude: learned; 0 = off): smooth-L1 of the head's pitch and roll,
    # in degrees, against the ground truth. The lift uses the true attitude while training.
    attitude_weight: float = 0.0


@dataclass(frozen=True)
class TrainConfig:
    network: str = "cpu"  # network config name (configs/network/NAME.yaml) or path
    network_overrides: tuple[str, ...] = ()  # key=value overrides of the network config
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    use_valid: bool = True  # False: validity weights off throughout (the paper's UKVW ablation)
    init_from: str = ""  # fine-tune: start from this checkpoint's / model.pt's weights (same network); not on resume
    seed: int = 0
    out: str = "runs/cpu"  # run directory (checkpoints, logs, config)
    checkpoint_every: int = 200  # optimiser steps between checkpoints
    val_every: int = 500  # optimiser steps between validations (0: only at the end)
    log_every: int = 10  # optimiser steps between CSV log rows
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    amp: bool = True  # bf16 autocast on CUDA (ignored on CPU)
    threads: int = 0  # torch CPU threads (0: torch's default)


def load_train_config(path: str | Path | None, overrides=()) -> TrainConfig:
    return load_config(TrainConfig, path, overrides)


# ----------------------------------------------------------------------------- helpers


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    return world, rank, local


def _device(spec: str, local_rank: int) -> torch.device:
    if spec == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    return torch.device(spec)


def _atomic_torch_save(obj, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


#: Network settings a fine-tuning run (``init_from``) may change: the calibration factor, the
#: lift stride (a finer stride adds FPN lateral layers, which start at zero: see :func:`load_grown`),
#: the attitude source (a learned head starts at its init) and the input size (every weight is
#: convolutional; the lift's tables are rebuilt for the new camera).
INIT_MAY_DIFFER = ("cov_scale", "lift_stride", "attitude", "image_width", "image_height", "crop_top", "pitch_ridge")


def load_grown(model: BEVOdometryNet, state: dict) -> list[str]:
    """Load ``state`` into ``model``, which may have layers the state lacks.

    FPN laterals of a finer ``lift_stride`` than the state's network are zero-initialised, so
    the grown network starts from the old one's features bilinearly upsampled to the finer
    stride; a new attitude head keeps its own initialisation (it starts at the nominal mount).
    Any other missing or unexpected key is an error. Returns the new layers' keys.
    """
    missing, unexpected = model.load_state_dict(state, strict=False)
    new_ok = ("image_encoder.fpn.lateral.", "attitude_head.")
    foreign = [k for k in missing if not k.startswith(new_ok)] + list(unexpected)
    if foreign:
        raise ConfigError(f"init_from: weights do not fit this network (e.g. {foreign[:3]})")
    params = dict(model.named_parameters())
    with torch.no_grad():
        for k in missing:
            if k.startswith("image_encoder.fpn.lateral.") and k in params:
                params[k].zero_()
    return sorted(missing)


def build_model(net_cfg: NetworkConfig, camera) -> BEVOdometryNet:
    return BEVOdometryNet(net_cfg, camera)


def camera_to_dict(camera) -> dict:
    return {
        "K": np.asarray(camera.K).tolist(),
        "T_body_cam": np.asarray(camera.T_body_cam).tolist(),
        "width": int(camera.width),
        "height": int(camera.height),
    }


def camera_from_dict(d: dict):
    from bevfg.types import Camera

    return Camera(np.array(d["K"]), np.array(d["T_body_cam"]), int(d["width"]), int(d["height"]))


def load_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """Read a training checkpoint, checking its format."""
    path = Path(path)
    if not path.is_file():
        from bevfg.errors import MissingFileError

        raise MissingFileError(path, "checkpoint")
    ckpt = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise BevfgError(f"{path}: not a bevfg checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
    return ckpt


def model_from_checkpoint(
    path: str | Path, camera=None, map_location="cpu", net_overrides=()
) -> tuple[BEVOdometryNet, dict]:
    """Rebuild the network of a checkpoint in eval mode.

    ``camera``: the camera of the images the model will see (a source camera: cropped and resized
    to the network's input, :func:`network.dataset.input_camera`); default the checkpoint's own.
    ``net_overrides``: ``key=value`` changes to its network config that keep the weights' shapes
    (the input size or crop, the pitch-aware solve: test-time study rows); a change of the input
    needs ``camera``.
    """
    from network.dataset import input_camera

    ckpt = load_checkpoint(path, map_location)
    where = f"{path}:network_config"
    net_cfg = from_dict(NetworkConfig, apply_overrides(ckpt["network_config"], net_overrides), where)
    stored = from_dict(NetworkConfig, ckpt["network_config"], where)
    same_input = all(getattr(net_cfg, k) == getattr(stored, k) for k in ("image_width", "image_height", "crop_top"))
    if camera is None and not same_input:
        raise ValueError("net_overrides change the network's input: give the camera of its images")
    cam = camera_from_dict(ckpt["camera"]) if camera is None else input_camera(camera, net_cfg)
    model = build_model(net_cfg, cam)
    model.load_state_dict(ckpt["model"])
    model.use_valid = bool((ckpt.get("train_config") or {}).get("use_valid", True))  # UKVW models match without
    model.eval()
    return model, ckpt


def _true_matches(est, T_gt: torch.Tensor, net_cfg: NetworkConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the true motion puts each keypoint of frame i in frame j (B, N, 2), and which count."""
    kp_i = est.kpts_i.float()
    R_ij, t_ij = T_gt[:, :2, :2], T_gt[:, :2, 2]
    q_true = torch.einsum("bji,bnj->bni", R_ij, kp_i - t_ij[:, None, :])  # R_ij^T (p - t_ij) = T_ji p
    c = net_cfg.cell
    lo = torch.tensor([net_cfg.x_min + c, net_cfg.y_min + c], device=kp_i.device)
    hi = torch.tensor([net_cfg.x_max - c, net_cfg.y_max - c], device=kp_i.device)
    inside = ((q_true > lo) & (q_true < hi)).all(-1)
    inside &= ((q_true - kp_i).abs() < net_cfg.window_m - c).all(-1)
    return q_true.detach(), inside


def _xi(T: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) SE(2) -> (B, 3) ``(x, y, theta)``."""
    return torch.stack([T[:, 0, 2], T[:, 1, 2], se2_theta(T)], dim=1)


def match_ce(est, T_gt: torch.Tensor, model) -> torch.Tensor:
    """Mean -log p(true match) over the keypoints whose true match is in the grid and window."""
    from network.keypoints import sample_bilinear

    cfg = model.cfg
    q_true, inside = _true_matches(est, T_gt, cfg)
    B, N, _ = est.prob.shape
    prob_maps = est.prob.float().reshape(B * N, 1, cfg.bev_rows, cfg.bev_cols)
    p = sample_bilinear(prob_maps, q_true.reshape(B * N, 1, 2), model.grid).reshape(B, N)
    ce = -torch.log(p.clamp(min=1e-12))
    return (ce * inside).sum() / inside.sum().clamp(min=1)


def match_loss(est, T_gt: torch.Tensor, net_cfg: NetworkConfig) -> torch.Tensor:
    """Mean Huber distance (m) between soft matches and the true positions of the keypoints.

    The true match of keypoint p (frame i, body metres) is ``T_ji p``; keypoints whose true
    match leaves the grid or the search window are not counted.
    """
    q_true, inside = _true_matches(est, T_gt, net_cfg)
    c = net_cfg.cell
    err = (est.kpts_j.float() - q_true).norm(dim=-1)
    huber = torch.where(err < c, 0.5 * err**2 / c, err - 0.5 * c)
    return (huber * inside).sum() / inside.sum().clamp(min=1)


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
    def __init__(self, path: Path, enabled: bool):
        self.path, self.enabled, self.fields = path, enabled, None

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


def train(cfg: TrainConfig, resume: bool = True, progress: bool = True) -> Path:
    """Train (or resume) a run. Returns the path of the final checkpoint."""
    _check_config(cfg)
    world, rank, local_rank = _dist_info()
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    device = _device(cfg.device, local_rank)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    main_rank = rank == 0
    out = Path(cfg.out)
    if main_rank:
        out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    net_cfg = load_network_config(cfg.network, cfg.network_overrides)
    if net_cfg.pose_head == "regress" and (cfg.optim.match_weight > 0 or cfg.optim.match_ce_weight > 0):
        raise ConfigError(
            "optim.match_weight / match_ce_weight need keypoint matches: set them to 0 for pose_head=regress"
        )
    if (net_cfg.attitude == "learned") != (cfg.optim.attitude_weight > 0):
        raise ConfigError(
            f"optim.attitude_weight ({cfg.optim.attitude_weight}) trains the attitude head: set it > 0 exactly "
            f"when the network has attitude: learned (this one: {net_cfg.attitude})"
        )

    # 1. Data: sequences, candidate pairs, the fixed validation pairs.
    train_seqs = open_training_sequences(cfg.data.train, "data.train")
    val_seqs = open_training_sequences(cfg.data.val, "data.val") if cfg.data.val else []
    store = FrameStore(train_seqs, net_cfg, augment=cfg.data.augment, seed=cfg.seed)
    if cfg.optim.depth_weight > 0:
        store.require_depth()
    if cfg.data.mirror_prob > 0:
        check_mirror_symmetric(store.camera, f"data.mirror_prob {cfg.data.mirror_prob} ({train_seqs[0].root})")
    pools = [build_pools(s.gt_se2, cfg.data.pairs) for s in train_seqs]
    val_store = FrameStore(val_seqs, net_cfg, augment=False, seed=cfg.seed, camera=store.camera) if val_seqs else None
    if val_store is not None:
        val_pools = [build_pools(s.gt_se2, cfg.data.pairs) for s in val_seqs]
        val_pairs = sample_epoch(val_pools, cfg.data.val_pairs, cfg.data.pairs, cfg.seed + 7919, 0)
        val_targets = np.concatenate([pair_targets(val_seqs[s].gt_se2, np.array([[i, j]])) for s, i, j in val_pairs])
    if main_rank:
        save_config(cfg, out / "config.yaml")
        save_config(net_cfg, out / "network.yaml")
        np.savez(
            out / "pairs_pools.npz",
            **{f"{k}_{n}": getattr(p, k) for n, p in enumerate(pools) for k in ("translation", "rotation", "static")},
        )

    # 2. Model, optimiser, schedule.
    model = build_model(net_cfg, store.camera).to(device)
    model.use_valid = cfg.use_valid  # validation and exports match as the training does
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.optim.lr_decay)
    state = {"step": 0, "epoch": 0, "pos": 0, "train_seconds": 0.0, "pairs_seen": 0}
    last = out / "last.ckpt"
    if resume and last.exists():
        ckpt = load_checkpoint(last, map_location=device)
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        state.update(ckpt["state"])
        torch.set_rng_state(ckpt["rng_cpu"])
        if main_rank:
            print(f"resuming {last} at step {state['step']} (epoch {state['epoch']}, pair {state['pos']})")
    elif cfg.init_from:  # fine-tuning: weights only; optimiser, schedule and counters start fresh
        init = load_checkpoint(cfg.init_from, map_location=device)
        theirs = to_dict(from_dict(NetworkConfig, init["network_config"], f"{cfg.init_from}:network_config"))
        # (read through the dataclass so fields added since it was saved take their defaults; the
        # calibration factor may differ: recalibrate after fine-tuning)
        diff = sorted(k for k, v in to_dict(net_cfg).items() if k not in INIT_MAY_DIFFER and theirs[k] != v)
        if diff:
            raise ConfigError(f"init_from {cfg.init_from}: its network config differs from this run's in {diff}")
        grown = load_grown(model, init["model"])
        if grown and main_rank:
            print(f"init_from: new layers zero-initialised (finer lift_stride): {', '.join(grown)}")
        if main_rank:
            print(f"fine-tuning from {cfg.init_from} (trained {init.get('state', {}).get('step')} steps)")
    ddp_model = model
    if world > 1:
        ddp_model = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    use_amp = cfg.amp and device.type == "cuda"

    def save(path: Path, metrics: dict | None = None) -> None:
        if not main_rank:
            return
        ckpt = {
            "format": CHECKPOINT_FORMAT,
            "network_config": to_dict(net_cfg),
            "train_config": to_dict(cfg),
            "camera": camera_to_dict(store.camera),
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "state": dict(state),
            "rng_cpu": torch.get_rng_state(),
            "metrics": metrics or {},
            "data": {"train": [str(s.root) for s in train_seqs], "val": [str(s.root) for s in val_seqs]},
        }
        _atomic_torch_save(ckpt, path)

    log = _CsvLog(out / "log.csv", main_rank)
    val_log = _CsvLog(out / "val.csv", main_rank)
    B = cfg.optim.batch_size
    n_epoch = cfg.data.pairs_per_epoch - cfg.data.pairs_per_epoch % B
    steps_per_epoch = n_epoch // B
    total = cfg.optim.epochs * steps_per_epoch
    if cfg.optim.max_steps is not None:
        total = min(total, cfg.optim.max_steps)
    budget_s = cfg.optim.time_budget_min * 60 if cfg.optim.time_budget_min else math.inf

    def run_validation() -> dict:
        if val_store is None:
            return {}
        m = validate(model, val_store, val_pairs, val_targets, device)
        m.update(step=state["step"], epoch=state["epoch"], train_seconds=round(state["train_seconds"], 1))
        val_log.write(m)
        return m

    bar = tqdm(total=total, initial=state["step"], disable=not (progress and main_rank), desc="train", unit="step")
    model.train()
    metrics: dict = {}
    stop = state["step"] >= total or state["train_seconds"] >= budget_s
    while not stop:
        pairs = sample_epoch(pools, n_epoch, cfg.data.pairs, cfg.seed, state["epoch"])
        for b in range(state["pos"], n_epoch, B):
            t0 = time.perf_counter()
            rows = pairs[b : b + B][rank::world]
            targets = np.concatenate([pair_targets(train_seqs[s].gt_se2, np.array([[i, j]])) for s, i, j in rows])
            img_i, img_j = store.batch(rows, augment_seed=(state["epoch"], b), device=device)
            T_gt = torch.as_tensor(targets, dtype=torch.float32, device=device)
            att = store.attitude_batch(rows, device) if net_cfg.attitude != "none" else None
            depth = store.depth_batch(rows, device) if cfg.optim.depth_weight > 0 else None
            flip = mirror_flags(len(rows), cfg.data.mirror_prob, (cfg.seed, 1361, rank, state["epoch"], b))
            if flip.any():
                img_i, img_j, T_gt, att, depth = mirror_batch(flip, img_i, img_j, T_gt, att, depth)
            step = state["step"]
            gct = step < cfg.optim.gct_steps
            use_valid = cfg.use_valid and step >= cfg.optim.gkp_steps
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_amp):
                est = ddp_model(img_i, img_j, R_ij_gt=T_gt[:, :2, :2] if gct else None, use_valid=use_valid,
                                return_depth=cfg.optim.depth_weight > 0, attitude=att)  # fmt: skip
            loss, parts = pose_loss(est.T_ij.float(), T_gt, alpha=cfg.optim.alpha)
            if cfg.optim.match_weight > 0:
                m_loss = match_loss(est, T_gt, net_cfg)
                loss = loss + cfg.optim.match_weight * m_loss
                parts = {**parts, "match": m_loss}
            if est.log_var is not None:  # regress head: fit its log-variances (no gradient to the pose)
                nll = regress_nll(_xi(est.T_ij.float()), est.log_var.float(), _xi(T_gt))
                loss = loss + nll
                parts = {**parts, "nll": nll}
            if cfg.optim.match_ce_weight > 0:
                ce = match_ce(est, T_gt, model)
                loss = loss + cfg.optim.match_ce_weight * ce
                parts = {**parts, "match_ce": ce}
            if cfg.optim.depth_weight > 0:
                d_loss = depth_ce(est.depth, depth)
                loss = loss + cfg.optim.depth_weight * d_loss
                parts = {**parts, "depth_ce": d_loss}
            if cfg.optim.attitude_weight > 0:
                a_loss = attitude_loss(est.attitude.float(), att)
                loss = loss + cfg.optim.attitude_weight * a_loss
                parts = {**parts, "attitude": a_loss}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
            opt.step()
            dt = time.perf_counter() - t0
            state["step"] += 1
            state["pos"] = b + B
            state["train_seconds"] += dt
            state["pairs_seen"] += B
            if state["step"] % cfg.log_every == 0 or state["step"] == 1:
                log.write(
                    {
                        "step": state["step"],
                        "epoch": state["epoch"],
                        "loss": float(loss.detach()),
                        **{k: float(v.detach()) for k, v in parts.items()},
                        "grad_norm": float(gnorm),
                        "lr": opt.param_groups[0]["lr"],
                        "gkp": int(not use_valid),
                        "gct": int(gct),
                        "pairs_per_s": round(B / dt, 3),
                        "train_seconds": round(state["train_seconds"], 1),
                    }
                )
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}", pairs_s=f"{B / dt:.1f}", epoch=state["epoch"])
            stop = state["step"] >= total or state["train_seconds"] >= budget_s
            if cfg.val_every and state["step"] % cfg.val_every == 0:
                metrics = run_validation()
            if state["step"] % cfg.checkpoint_every == 0 or stop:
                save(last, metrics)
            if stop:
                break
        else:
            state["epoch"] += 1
            state["pos"] = 0
            sched.step()
    bar.close()
    metrics = run_validation() or metrics
    save(last, metrics)
    if main_rank:
        save(out / "final.ckpt", metrics)
    if world > 1:
        torch.distributed.barrier()
    return out / "final.ckpt"


def _check_config(cfg: TrainConfig) -> None:
    if cfg.optim.batch_size < 1:
        raise ConfigError("optim.batch_size must be >= 1")
    if cfg.optim.depth_weight < 0:
        raise ConfigError(f"optim.depth_weight must be >= 0, got {cfg.optim.depth_weight}")
    if cfg.optim.attitude_weight < 0:
        raise ConfigError(f"optim.attitude_weight must be >= 0, got {cfg.optim.attitude_weight}")
