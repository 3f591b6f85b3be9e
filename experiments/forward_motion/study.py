"""The forward-motion study: train variants for the same wall-clock budget on
the same data, evaluate all of them and the no-image baselines on held-out sequences,
and write one table.

Each variant is a training config plus ``key=value`` overrides; training runs through
``bevfg train`` in subprocesses (resumable: rerunning the study continues unfinished
runs and skips finished ones). A config is a recipe name: the study's own
(``experiments/forward_motion/configs/train/NAME.yaml``) or, where a variant is a stage of a
shipped model, the product's (``configs/train/NAME.yaml``). Runner: ``run.py``; results and
conclusions: ``NOTES.md``.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.eval import evaluate
from bevfg.eval.steps import baseline_steps, chain_steps, gt_steps, mean_step, step_errors
from bevfg.geometry import nonholonomic_step
from bevfg.io import atomic_write_text


@dataclass(frozen=True)
class Variant:
    name: str
    config: str  # training config name or path ("" for a test-time variant of another: ``checkpoint_of``)
    overrides: tuple[str, ...] = ()
    note: str = ""
    checkpoint_of: str = ""  # evaluate this variant's checkpoint instead of training one
    # what the test frames are lifted at (network.heldout.predict_steps): "auto", "true" (ground-truth
    # pitch and roll), "gyro" (integrated from a simulated 3-axis gyro), "imu" (integrated from the
    # sequence's own three-axis imu.csv, as bevfg run does), "nominal"
    attitude: str = "auto"
    # network config changes the test frames are encoded with (a test-time variant of another's weights)
    net_overrides: tuple[str, ...] = ()
    # > 0: each network step refined by ipm-level seeded with it, kept when within this many
    # metres of the network's step (refined_steps: a hybrid test-time variant)
    refine_gate_m: float = 0.0
    # forward reach of the refining tracker's BEV, metres (ipm-level's x_range is (3, this))
    refine_x_max_m: float = 25.0
    # > 0: the tracker fits only the matches within this many metres ahead in a step's later frame
    # (ipm-level's fit_x_max)
    refine_fit_x_max_m: float = 0.0
    # each step's lateral translation replaced by the one its forward motion and yaw imply for a
    # vehicle rolling without side slip (bevfg.geometry.nonholonomic_step; the simulator's body
    # origin is the rear-axle centre)
    nonholonomic: bool = False
    # the refining tracker's BEV reaches this far either side, metres (ipm-level's y_range)
    refine_y_half_m: float = 6.0
    # > 0: each refined step's yaw moves this share of the way to the tracker's fit of its
    # matches over the whole reach (bevfg.frontends.ground_refined.blend_yaw) ...
    refine_yaw_weight: float = 0.0
    # ... of those within this many metres either side (0: all; GroundRefineConfig's yaw_y_half_m)
    refine_yaw_y_half_m: float = 0.0

    def test_time(self) -> dict:
        """The step post-processing of this variant that differs from none (evaluate_study's ``post``)."""
        out = {"refine_gate_m": self.refine_gate_m} if self.refine_gate_m else {}
        if self.refine_gate_m and self.refine_x_max_m != 25.0:
            out["refine_x_max_m"] = self.refine_x_max_m
        if self.refine_gate_m and self.refine_fit_x_max_m:
            out["refine_fit_x_max_m"] = self.refine_fit_x_max_m
        if self.refine_gate_m and self.refine_y_half_m != 6.0:
            out["refine_y_half_m"] = self.refine_y_half_m
        if self.refine_gate_m and self.refine_yaw_weight:
            out["refine_yaw_weight"] = self.refine_yaw_weight
        if self.refine_gate_m and self.refine_yaw_weight and self.refine_yaw_y_half_m:
            out["refine_yaw_y_half_m"] = self.refine_yaw_y_half_m
        if self.nonholonomic:
            out["nonholonomic"] = True
        return out


#: A variant evaluated as the ``bev-dwpvo-ground`` front end runs it with its defaults (the gyro's
#: attitude, the tracker's gate and fit reach, the no-slip lateral motion).
BEV_DWPVO_GROUND = {
    "attitude": "imu",
    "refine_gate_m": 0.8,
    "refine_fit_x_max_m": 10.0,
    "refine_yaw_weight": 0.5,
    "refine_yaw_y_half_m": 1.5,
    "nonholonomic": True,
}
#: bev-dwpvo-ground before the yaw blend (the tracker over the BEV's whole ±6 m, the network's yaw).
BEV_DWPVO_GROUND_NO_YAW_BLEND = {
    "attitude": "imu",
    "refine_gate_m": 0.8,
    "refine_fit_x_max_m": 10.0,
    "nonholonomic": True,
}


#: The study's own training recipes (the stages of the shipped models are the product's, configs/train/).
CONFIG_DIR = Path(__file__).resolve().parent / "configs" / "train"


def recipe(name: str) -> str:
    """What ``bevfg train`` is given for a variant's config ``name``: the study's recipe file, else the name."""
    own = CONFIG_DIR / f"{name}.yaml"
    return str(own) if own.is_file() else name


#: The shipped models (repository paths) by the variant each was trained as.
SHIPPED = {
    "cpu_v3_ft": "models/bevdwpvo-cpu/model.pt",
    "cpu_v3_crop": "models/bevdwpvo-cpu-level/model.pt",
    "bev_regress": "models/bevregress-cpu/model.pt",
}


def link_shipped(out: Path, root: Path) -> Path:
    """Make ``out`` a study directory whose variants' checkpoints are the shipped models under ``root``.

    Each ``out/<variant>/final.ckpt`` is a symbolic link to its ``model.pt``, so the rows' caches are
    written under ``out``, not beside the shipped files.
    """
    for name, model in SHIPPED.items():
        link = out / name / "final.ckpt"
        link.parent.mkdir(parents=True, exist_ok=True)
        if not link.is_symlink():
            link.symlink_to((root / model).resolve())
    return out


def variant_checkpoint(v: Variant, out: Path) -> Path:
    """Where variant ``v``'s final checkpoint lies under the study directory ``out``."""
    return out / (v.checkpoint_of or v.name) / "final.ckpt"


#: The study's variants; the first is the shipped design.
VARIANTS = (
    Variant("cpu", "cpu_sim", (), "shipped: ground-plane depth prior, stride-4 lift, 0.2 m bins, learnable tau"),
    Variant("cpu_ukvw", "cpu_sim", ("use_valid=false",), "as cpu, validity weights off (paper's UKVW ablation)"),
    Variant("cpu_noprior", "cpu_sim", ("network=cpu_noprior",), "paper-faithful pose-only lifting (no prior)"),
    Variant(
        "cpu_v3",
        "cpu_sim",
        ("network_overrides=[bev_norm=mass, desc_center=true, input_highpass=true]", "optim.match_ce_weight=0.5"),
        "as cpu + mass-normalised centred BEV, centred descriptors, high-pass input, match cross-entropy",
    ),
    Variant(
        "cpu_v3_ukvw",
        "bevdwpvo-cpu_stage1",
        ("use_valid=false", "optim.max_steps=1037", "optim.time_budget_min=null"),
        "as cpu_v3 (same steps), validity weights off: the UKVW ablation of the shipped design",
    ),
    Variant(
        "bev_regress",
        "bevregress-cpu",
        ("optim.max_steps=1037", "optim.time_budget_min=null"),
        "paper's BEV + CNNs + MLPs: cpu_v3's BEV encoder, pose regressed (same steps)",
    ),
    Variant(
        "cpu_v3_long",
        "bevdwpvo-cpu_stage1",
        ("optim.max_steps=3689", "optim.time_budget_min=null"),
        "cpu_v3 trained on to a 135-min budget (resumed from its step 1037, 1 thread)",
    ),
    Variant(
        "cpu_v3_ft",
        "bevdwpvo-cpu_stage2",
        ("init_from=runs/study/cpu_v3_long/final.ckpt",),
        "cpu_v3_long fine-tuned at lr 2e-4 for 1008 steps (15 min, 2 threads): the shipped model",
    ),
    Variant(
        "cpu_v3_ft2",
        "bevdwpvo-cpu-level_stage1",
        ("init_from=runs/study/cpu_v3_ft/final.ckpt",),
        "cpu_v3_ft fine-tuned 1200 more steps at lr 1e-4, decaying 0.7 per epoch (the lr lever, run out)",
    ),
    Variant(
        "cpu_v3_s2",
        "stride2_ft",
        ("init_from=runs/study/cpu_v3_ft/final.ckpt",),
        "as cpu_v3_ft2, grown to lift stride 2 (finer lifting: 2x the image rows per metre of ground)",
    ),
    Variant(
        "cpu_v3_depth",
        "depth_ft",
        ("init_from=runs/study/cpu_v3_ft/final.ckpt",),
        "as cpu_v3_ft2 + depth cross-entropy on rendered depth (weight 1; data/sim_depth: same worlds + depth)",
    ),
    Variant(
        "cpu_v3_depth2",
        "depth_ft2",
        ("init_from=runs/study/cpu_v3_depth/final.ckpt",),
        "cpu_v3_depth trained on 1500 steps at lr 3e-4 decaying 0.7 per epoch, depth loss on",
    ),
    Variant(
        "cpu_v3_ft3",
        "shipped_ft3",
        ("init_from=runs/study/cpu_v3_ft2/final.ckpt",),
        "control of cpu_v3_depth2: cpu_v3_ft2 trained on with the same stage, no depth loss",
    ),
    Variant(
        "cpu_v3_ft_trueatt",
        "",
        note="the shipped cpu_v3_ft, each test frame lifted at its true pitch and roll (test-time oracle)",
        checkpoint_of="cpu_v3_ft",
        attitude="true",
    ),
    Variant(
        "cpu_v3_ft3_trueatt",
        "",
        note="cpu_v3_ft3, each test frame lifted at its true pitch and roll (test-time oracle)",
        checkpoint_of="cpu_v3_ft3",
        attitude="true",
    ),
    Variant(
        "cpu_v3_level",
        "bevdwpvo-cpu-level_stage2",
        ("init_from=runs/study/cpu_v3_ft2/final.ckpt",),
        "cpu_v3_ft3's stage with every frame lifted at its true pitch and roll, training and test (attitude: given)",
    ),
    Variant(
        "cpu_v3_level_gyro",
        "",
        note="cpu_v3_level, test frames lifted at pitch and roll integrated from a simulated 3-axis gyro (leak 2 s)",
        checkpoint_of="cpu_v3_level",
        attitude="gyro",
    ),
    Variant(
        "cpu_v3_level_nominal",
        "",
        note="cpu_v3_level, test frames lifted at the nominal mount (no attitude source)",
        checkpoint_of="cpu_v3_level",
        attitude="nominal",
    ),
    Variant(
        "cpu_v3_level2",
        "bevdwpvo-cpu-level_stage3",
        ("init_from=runs/study/cpu_v3_level/final.ckpt",),
        "cpu_v3_level trained on 2500 steps at lr 1e-4 decaying 0.7 per epoch, still at the true attitude",
    ),
    Variant(
        "cpu_v3_level2_gyro",
        "",
        note="cpu_v3_level2, test frames lifted at the gyro-integrated pitch and roll (leak 2 s)",
        checkpoint_of="cpu_v3_level2",
        attitude="gyro",
    ),
    Variant(
        "cpu_v3_level2_imu",
        "",
        note="cpu_v3_level2 lifted at the pitch and roll from the test sequences' own imu.csv (as bevfg run)",
        checkpoint_of="cpu_v3_level2",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_att",
        "attitude_ft",
        ("init_from=runs/study/cpu_v3_ft2/final.ckpt",),
        "cpu_v3_ft3's stage + an attitude head (trained on the true attitude); the head's estimate lifts at test",
    ),
    Variant(
        "cpu_v3_att_trueatt",
        "",
        note="cpu_v3_att lifted at the true attitude at test instead of its head's (the head's ceiling)",
        checkpoint_of="cpu_v3_att",
        attitude="true",
    ),
    Variant(
        "cpu_v3_full",
        "bevdwpvo-cpu-level_stage4",
        ("init_from=runs/study/cpu_v3_level2/final.ckpt",),
        "cpu_v3_level2 grown to the simulator's native 640x192 input, 1000 steps at lr 2e-4, true attitude",
    ),
    Variant(
        "cpu_v3_full_imu",
        "",
        note="cpu_v3_full lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_full",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_ft_pitch",
        "",
        note="the shipped cpu_v3_ft with the pitch-aware translation solve (pitch_ridge 1000, chosen on validation)",
        checkpoint_of="cpu_v3_ft",
        net_overrides=("pitch_ridge=1000",),
    ),
    Variant(
        "cpu_v3_ft_crop",
        "",
        note="the shipped cpu_v3_ft fed only the bottom half of each image at its own scale (crop_top 0.5, 320x48)",
        checkpoint_of="cpu_v3_ft",
        net_overrides=("image_height=48", "crop_top=0.5"),
    ),
    Variant(
        "cpu_v3_crop_init",
        "",
        note="cpu_v3_full, untrained further, fed only the bottom half of each image (crop_top 0.5, 640x96)",
        checkpoint_of="cpu_v3_full",
        net_overrides=("image_height=96", "crop_top=0.5"),
    ),
    Variant(
        "cpu_v3_crop",
        "bevdwpvo-cpu-level_stage5",
        ("init_from=runs/study/cpu_v3_full/final.ckpt",),
        "cpu_v3_full trained on the bottom half of each image at native resolution (640x96), 90 min, true attitude",
    ),
    Variant(
        "cpu_v3_crop_imu",
        "",
        note="cpu_v3_crop lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_crop_imu_refined",
        "",
        note="cpu_v3_crop_imu, each step's forward motion refined by ipm-level seeded with it (gate 0.8 m)",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        refine_gate_m=0.8,
    ),
    Variant(
        "cpu_v3_crop_ft",
        "crop_ft",
        ("init_from=runs/study/cpu_v3_crop/final.ckpt",),
        "cpu_v3_crop trained on 100 min at lr 1e-4 with its own pairs (0.5-6 m), beside cpu_v3_crop_short",
    ),
    Variant(
        "cpu_v3_crop_ft_imu",
        "",
        note="cpu_v3_crop_ft lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_crop_ft",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_crop_short",
        "crop_short",
        ("init_from=runs/study/cpu_v3_crop/final.ckpt",),
        "cpu_v3_crop_ft's stage on pairs drawn as the test steps are: 0.3-3.5 m, rotation pool up to 3.5 m",
    ),
    Variant(
        "cpu_v3_crop_short_imu",
        "",
        note="cpu_v3_crop_short lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_crop_short",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_crop_short_imu_refined",
        "",
        note="cpu_v3_crop_short_imu, each step's forward motion refined by ipm-level seeded with it (gate 0.8 m)",
        checkpoint_of="cpu_v3_crop_short",
        attitude="imu",
        refine_gate_m=0.8,
    ),
    Variant(
        "cpu_v3_crop_lvl",
        "crop_lvl",
        ("init_from=runs/study/cpu_v3_crop/final.ckpt",),
        "cpu_v3_crop_ft's stage on the ground-levelled labels (its control: cpu_v3_crop_ft)",
    ),
    Variant(
        "cpu_v3_crop_lvl_imu",
        "",
        note="cpu_v3_crop_lvl lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_crop_lvl",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_crop_lvl_imu_refined_fit10_nh",
        "",
        note="cpu_v3_crop_lvl_imu refined as cpu_v3_crop_imu_refined_fit10_nh (bev-dwpvo-ground)",
        checkpoint_of="cpu_v3_crop_lvl",
        **BEV_DWPVO_GROUND_NO_YAW_BLEND,
    ),
    Variant(
        "cpu_v3_crop_mirror",
        "crop_mirror",
        ("init_from=runs/study/cpu_v3_crop/final.ckpt",),
        "cpu_v3_crop_lvl with half the training pairs mirrored left-right (its control: cpu_v3_crop_lvl)",
    ),
    Variant(
        "cpu_v3_crop_mirror_imu",
        "",
        note="cpu_v3_crop_mirror lifted at the pitch and roll from the test sequences' imu.csv",
        checkpoint_of="cpu_v3_crop_mirror",
        attitude="imu",
    ),
    Variant(
        "cpu_v3_crop_mirror_imu_ground",
        "",
        note="cpu_v3_crop_mirror_imu as bev-dwpvo-ground runs it (cpu_v3_crop_imu_ground)",
        checkpoint_of="cpu_v3_crop_mirror",
        **BEV_DWPVO_GROUND,
    ),
    Variant(
        "cpu_v3_crop_imu_ground",
        "",
        note="cpu_v3_crop_imu as bev-dwpvo-ground runs it: forward from the tracker's near "
        "fit, the yaw half way to its fit over the whole reach within 1.5 m either side, the no-slip lateral motion",
        checkpoint_of="cpu_v3_crop",
        **BEV_DWPVO_GROUND,
    ),
    Variant(
        "cpu_v3_crop_imu_ground_band",
        "",
        note="cpu_v3_crop_imu_ground with the tracker's BEV itself cut to 1.5 m either side (tried first)",
        checkpoint_of="cpu_v3_crop",
        **{**BEV_DWPVO_GROUND, "refine_y_half_m": 1.5, "refine_yaw_y_half_m": 0.0},
    ),
    Variant(
        "cpu_v3_crop_imu_refined_fit10_nh_band",
        "",
        note="cpu_v3_crop_imu_refined_fit10_nh with the tracker within 1.5 m either side (the network's yaw)",
        checkpoint_of="cpu_v3_crop",
        **{**BEV_DWPVO_GROUND_NO_YAW_BLEND, "refine_y_half_m": 1.5},
    ),
    Variant(
        "cpu_v3_crop_imu_nh",
        "",
        note="cpu_v3_crop_imu, each step's lateral motion from its forward motion and yaw (no side slip)",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        nonholonomic=True,
    ),
    Variant(
        "cpu_v3_crop_imu_refined_nh",
        "",
        note="cpu_v3_crop_imu_refined, then each step's lateral motion from its forward motion and yaw",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        refine_gate_m=0.8,
        nonholonomic=True,
    ),
    Variant(
        "cpu_v3_crop_imu_refined13",
        "",
        note="cpu_v3_crop_imu_refined with the tracker's BEV 3-13 m ahead instead of 3-25 m",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        refine_gate_m=0.8,
        refine_x_max_m=13.0,
    ),
    Variant(
        "cpu_v3_crop_imu_refined_fit10",
        "",
        note="cpu_v3_crop_imu_refined, the tracker fitting the matches within 10 m ahead in a step's later frame",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        refine_gate_m=0.8,
        refine_fit_x_max_m=10.0,
    ),
    Variant(
        "cpu_v3_crop_imu_refined_fit10_nh",
        "",
        note="cpu_v3_crop_imu_refined_fit10, then each step's lateral motion from its forward motion and yaw "
        "(bev-dwpvo-ground)",
        checkpoint_of="cpu_v3_crop",
        **BEV_DWPVO_GROUND_NO_YAW_BLEND,
    ),
    Variant(
        "cpu_v3_crop_imu_refined13_nh",
        "",
        note="cpu_v3_crop_imu_refined13, then each step's lateral motion from its forward motion and yaw",
        checkpoint_of="cpu_v3_crop",
        attitude="imu",
        refine_gate_m=0.8,
        refine_x_max_m=13.0,
        nonholonomic=True,
    ),
)


def train_variants(variants, out: Path, budget_min: float, parallel: int, threads: int = 1) -> dict[str, Path]:
    """Train every variant (``parallel`` at a time) into ``out/<name>``; returns final checkpoints."""
    pending = list(variants)
    running: list[tuple[Variant, subprocess.Popen]] = []
    finals = {}
    while pending or running:
        while pending and len(running) < parallel:
            v = pending.pop(0)
            if v.checkpoint_of:  # test-time variant: nothing to train (its base is listed before it)
                finals[v.name] = variant_checkpoint(v, out)
                continue
            run_dir = out / v.name
            final = run_dir / "final.ckpt"
            if final.exists():
                finals[v.name] = final
                continue
            run_dir.mkdir(parents=True, exist_ok=True)
            # The study's budget first, so a variant's own overrides (a step count, a longer budget) win.
            cmd = [sys.executable, "-m", "bevfg", "train", recipe(v.config), f"optim.time_budget_min={budget_min}",
                   *v.overrides, f"out={run_dir}", f"threads={threads}", "--no-progress"]  # fmt: skip
            log = open(run_dir / "train.log", "a")  # closed when the process ends
            print(f"study: training {v.name}: {' '.join(cmd[2:])}")
            running.append((v, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)))
        for v, p in list(running):
            if p.poll() is not None:
                running.remove((v, p))
                if p.returncode != 0:
                    raise RuntimeError(f"training {v.name} failed (exit {p.returncode}); see {out / v.name}/train.log")
                finals[v.name] = out / v.name / "final.ckpt"
        time.sleep(5)
    return finals


def pool_errors(errs: list) -> dict:
    """Pool per-sequence step errors weighted by step count (percentages re-weighted by length)."""
    n = np.array([e.n_steps for e in errs], dtype=float)
    L = np.array([e.mean_step_m * e.n_steps for e in errs])
    out = {
        "trans_err_pct": float(np.sum([e.trans_err_pct * w for e, w in zip(errs, L, strict=True)]) / L.sum()),
        "forward_err_pct": float(np.sum([e.forward_err_pct * w for e, w in zip(errs, L, strict=True)]) / L.sum()),
        "yaw_err_deg": float(np.sum([e.yaw_err_deg * w for e, w in zip(errs, n, strict=True)]) / n.sum()),
    }
    corrs = [e.forward_corr for e in errs if np.isfinite(e.forward_corr)]
    out["forward_corr"] = float(np.mean(corrs)) if corrs else float("nan")
    return out


def _mean_eval(evals: list) -> dict:
    rows = [e.row() for e in evals]
    out = {}
    for k in ("rte2d_pct", "rre2d_deg_per_100m", "d_scale"):
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = float(np.mean(vals)) if vals else None
    return out


def _cache_key(ckpt: Path, test_seqs, stride: int, lengths, attitude: str = "auto", net_overrides=()) -> dict:
    """What a variant's cached row depends on: the checkpoint file and the evaluation settings."""
    st = ckpt.stat()
    key = {"ckpt": str(ckpt.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns, "stride": stride,
           "lengths": list(lengths or ()), "test": [str(s.root) for s in test_seqs]}  # fmt: skip
    if net_overrides:
        key["net_overrides"] = list(net_overrides)
    return key if attitude == "auto" else {**key, "attitude": attitude}


def _lifts_at_true_attitude(ckpt: Path, attitude: str) -> bool:
    """Whether a variant's test frames are lifted at their ground-truth attitude."""
    if attitude != "auto":
        return attitude == "true"
    from network.checkpoint import load_checkpoint

    return (load_checkpoint(ckpt)["network_config"] or {}).get("attitude") == "given"


def evaluate_study(
    finals: dict[str, Path],
    train_seqs,
    test_seqs,
    stride: int,
    lengths,
    attitude: dict | None = None,
    net_overrides: dict | None = None,
    classical: bool = False,
    post: dict | None = None,
    cache_tag: str = "",
) -> list[dict]:
    """One row per variant and per baseline, pooled over the test sequences.

    ``post``: variant name -> how its steps are post-processed (:meth:`Variant.test_time`; own
    cache file): ``refine_gate_m`` (> 0: the gate of the ground-resolution refinement,
    :func:`refined_steps`) with ``refine_x_max_m`` (the tracker's forward reach) and
    ``refine_fit_x_max_m`` (the reach of the matches it fits, in the later frame), and
    ``nonholonomic`` (lateral translation from forward motion and yaw,
    :func:`bevfg.geometry.nonholonomic_step`, after any refinement). ``classical``: also a row of the training-free
    ``ipm-level`` front end at the test worlds' own gyro attitude (:func:`classical_steps`; needs
    three-axis ``imu.csv`` logs), the reference.

    ``attitude``: variant name -> what its test frames are lifted at (default "auto"; see
    :func:`network.heldout.predict_steps`). ``net_overrides``: variant name -> network config
    changes its test frames are encoded with (the weights unchanged). A variant's row is cached
    beside its checkpoint (``study_row.json``, ``study_row_<attitude>.json``, or with network
    changes ``study_row_<variant>.json``) and reused while the checkpoint
    file and the evaluation settings are unchanged, so adding a variant re-evaluates only
    the new one. ``cache_tag`` (e.g. "val") names cache files of an evaluation on other than
    the study's test worlds, so that it does not replace the test rows' caches.
    """
    import torch

    from network.checkpoint import load_checkpoint, model_from_checkpoint
    from network.heldout import predict_steps

    lengths = tuple(lengths) or None
    rows = []

    def add(name, per_seq_steps, extra=None):
        errs, evals = [], []
        for seq, (frames, steps) in zip(test_seqs, per_seq_steps, strict=True):
            T_gt = gt_steps(seq.gt_se2, frames)
            errs.append(step_errors(T_gt, steps))
            gt = chain_steps(T_gt, seq.stamps[frames], frames)
            evals.append(evaluate(gt, chain_steps(steps, seq.stamps[frames], frames), lengths=lengths))
        m = _mean_eval(evals)
        row = {"variant": name, **{f"step_{k}": v for k, v in pool_errors(errs).items()}}
        row.update(rte_pct=m["rte2d_pct"], rre_deg_per_100m=m["rre2d_deg_per_100m"], d_scale=m["d_scale"])
        row["per_sequence_step_trans_err_pct"] = {
            seq.name: e.trans_err_pct for seq, e in zip(test_seqs, errs, strict=True)
        }
        row.update(extra or {})
        rows.append(row)

    torch.set_num_threads(2)
    for name, ckpt_path in finals.items():
        ckpt_path = Path(ckpt_path)
        source = (attitude or {}).get(name, "auto")
        changes = tuple((net_overrides or {}).get(name, ()))
        how = dict((post or {}).get(name, {}))
        gate = float(how.get("refine_gate_m", 0.0))
        key = _cache_key(ckpt_path, test_seqs, stride, lengths, source, changes)
        if _lifts_at_true_attitude(ckpt_path, source):
            key["true_attitude"] = "ground"  # over the ground plane (rows before it: over the first frame)
        key.update(how)
        cache = ckpt_path.with_name("study_row.json" if source == "auto" else f"study_row_{source}.json")
        if changes or how:
            cache = ckpt_path.with_name(f"study_row_{name}.json")
        if cache_tag:
            cache = cache.with_name(f"{cache.stem}.{cache_tag}.json")
        if cache.is_file():
            cached = json.loads(cache.read_text())
            if cached.get("key") == key:
                rows.append({**cached["row"], "variant": name})
                continue
        model, _ = model_from_checkpoint(ckpt_path, test_seqs[0].camera, net_overrides=changes)
        preds = [predict_steps(model, seq, stride, attitude=source) for seq in test_seqs]
        extra = {}
        if gate:
            names = {"refine_x_max_m": "x_max_m", "refine_fit_x_max_m": "fit_x_max_m",
                     "refine_y_half_m": "y_half_m", "refine_yaw_weight": "yaw_weight",
                     "refine_yaw_y_half_m": "yaw_y_half_m"}  # fmt: skip
            reach = {arg: how[key] for key, arg in names.items() if key in how}  # else refined_steps' defaults
            refined = [
                refined_steps(seq, fr, st, gate, **reach) for seq, (fr, st) in zip(test_seqs, preds, strict=True)
            ]
            preds = [(fr, r[0]) for (fr, _), r in zip(preds, refined, strict=True)]
            extra = {
                k: float(np.mean([r[1][k] for r in refined])) for k in ("refined_fraction", "yaw_blended_fraction")
            }
        if how.get("nonholonomic"):
            preds = [(fr, nonholonomic_step(st)) for fr, st in preds]
        st = load_checkpoint(ckpt_path)["state"]
        add(name, preds, {"train_min": round(st["train_seconds"] / 60, 1), "steps": st["step"],
                          "pairs": st["pairs_seen"], **extra})  # fmt: skip
        atomic_write_text(cache, json.dumps({"key": key, "row": rows[-1]}, indent=2, default=str) + "\n")
    train_steps = [gt_steps(s.gt_se2, np.arange(0, len(s), stride)) for s in train_seqs]
    mean = mean_step(train_steps) if train_steps else None
    for kind, label in (("zero", "baseline: zero motion"), ("constant", "baseline: constant mean step"),
                        ("oracle_prev", "ceiling: previous GT step")):  # fmt: skip
        if kind == "constant" and mean is None:
            continue  # no training sequences, no mean step
        per = []
        for seq in test_seqs:
            frames = np.arange(0, len(seq), stride)
            per.append((frames, baseline_steps(kind, gt_steps(seq.gt_se2, frames), mean)))
        add(label, per)
    if classical:
        add("reference: ipm-level, gyro attitude", [classical_steps(seq, stride) for seq in test_seqs])
    return rows


def ground_codes(
    seq, frames: np.ndarray, x_max_m: float = 25.0, fit_x_max_m: float | None = None, y_half_m: float = 6.0
) -> tuple:
    """An ``ipm-level`` front end (BEV 3 to ``x_max_m`` metres ahead and ``y_half_m`` either side,
    fitting the matches within ``fit_x_max_m`` in the later frame) and its codes of ``frames``,
    each warped at the sequence's gyro attitude."""
    from bevfg.frontends import make_frontend
    from network.dataset import imu_attitude

    fe = make_frontend(
        "ipm-level",
        seq.camera,
        x_range=(3.0, float(x_max_m)),
        y_range=(-float(y_half_m), float(y_half_m)),
        fit_x_max=fit_x_max_m,
    )
    att = imu_attitude(seq, frames)
    return fe, [
        fe.encode(seq.image(int(k)), int(k), float(seq.stamps[k]), attitude=a) for k, a in zip(frames, att, strict=True)
    ]


def refined_steps(
    seq,
    frames: np.ndarray,
    steps: np.ndarray,
    gate_m: float,
    x_max_m: float = 25.0,
    fit_x_max_m: float | None = None,
    y_half_m: float = 6.0,
    yaw_weight: float = 0.0,
    yaw_y_half_m: float = 0.0,
) -> tuple[np.ndarray, dict]:
    """Network steps (M-1, 3, 3) between ``frames`` (M,), their forward motion refined at ground resolution.

    The product's :class:`bevfg.frontends.ground_refined.GroundRefiner` (the ``bev-dwpvo-ground``
    front end's refinement) with this variant's settings, each frame warped at the sequence's gyro
    attitude (``network.dataset.imu_attitude``): the tracker starts from the network's step, and its
    forward translation replaces the network's when its fit is ok and within ``gate_m`` metres
    (NOTES.md §19: its forward errors are a third of the network's, its yaw errors twice).
    ``x_max_m``, ``y_half_m``: the tracker BEV's reach; ``fit_x_max_m``: the forward fit's reach
    (None: all matches); ``yaw_weight`` > 0: the yaw moves this share of the way to the tracker's
    heading fit, over the matches within ``yaw_y_half_m`` either side (0: the whole reach). The
    no-slip lateral motion is left to the caller (``evaluate_study`` applies it to every variant
    that asks, refined or not). Returns the steps and
    ``{"refined_fraction": ..., "yaw_blended_fraction": ...}``.
    """
    from bevfg.frontends.ground_refined import GroundRefineConfig, GroundRefiner
    from network.dataset import imu_attitude

    if not gate_m > 0:
        raise ValueError(f"gate_m must be > 0, got {gate_m}")
    cfg = GroundRefineConfig(
        gate_m=gate_m, fit_x_max_m=fit_x_max_m, yaw_y_half_m=yaw_y_half_m or None, yaw_weight=yaw_weight,
        nonholonomic=False, x_max_m=x_max_m, y_half_m=y_half_m,
    )  # fmt: skip
    refiner = GroundRefiner(seq.camera, cfg)
    att = imu_attitude(seq, frames)
    codes = [
        refiner.encode(seq.image(int(k)), int(k), float(seq.stamps[k]), a) for k, a in zip(frames, att, strict=True)
    ]
    out, used, turned = np.array(steps, dtype=np.float64), 0, 0
    for n, (ci, cj) in enumerate(itertools.pairwise(codes)):
        step = refiner.refine(steps[n], ci, cj, prior=steps[n])
        out[n], used, turned = step.T_ij, used + step.refined, turned + step.yaw_blended
    n = max(len(steps), 1)
    return out, {"refined_fraction": used / n, "yaw_blended_fraction": turned / n}


def classical_steps(seq, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames (M,) and steps (M-1, 3, 3) of the training-free ``ipm-level`` front end on a sequence.

    Each frame is warped at the pitch and roll integrated from the sequence's own three-axis
    gyro (``imu.csv``, as ``bevfg run`` does; ``network.dataset.imu_attitude``): the classical
    reference for what a metric BEV front end gets from the same images and attitude. A failed
    match (``ok`` false) counts as its identity step, as the pipeline's raw chain would take it.
    """
    frames = np.arange(0, len(seq), stride)
    fe, codes = ground_codes(seq, frames)
    return frames, np.stack([fe.match(a, b).T_ij for a, b in itertools.pairwise(codes)])


COLUMNS = (
    ("variant", "variant", "{}"),
    ("step_trans_err_pct", "step t err %", "{:.1f}"),
    ("step_forward_err_pct", "step fwd err %", "{:.1f}"),
    ("step_yaw_err_deg", "step yaw err deg", "{:.3f}"),
    ("step_forward_corr", "fwd corr", "{:.2f}"),
    ("rte_pct", "RTE %", "{:.2f}"),
    ("rre_deg_per_100m", "RRE deg/100m", "{:.2f}"),
    ("d_scale", "D_scale", "{:.3f}"),
    ("train_min", "train min", "{}"),
    ("steps", "steps", "{}"),
)


def format_rows(rows: list[dict]) -> str:
    def cell(r, k, fmt):
        v = r.get(k)
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return "-"
        return fmt.format(v)

    lines = ["| " + " | ".join(c[1] for c in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r, k, f) for k, _, f in COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


def write_results(rows: list[dict], out: Path, meta: dict) -> Path:
    atomic_write_text(out / "study.json", json.dumps({"meta": meta, "rows": rows}, indent=2, default=str) + "\n")
    atomic_write_text(out / "study.md", format_rows(rows) + "\n")
    return out / "study.md"
