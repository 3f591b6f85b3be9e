# Real frames only: the shipped image-only model fine-tuned on KITTI 07 frames 0-159, validated on 06
# frames 0-50; 25 min of step time at one thread (this run gave the ft07 rows of docs/training.md).
network: cpu
network_overrides: ["bev_norm=mass", "desc_center=true", "input_highpass=true"]
data:
  train: ["data/kitti07_snippet"]
  val: ["data/kitti06_snippet"]
  pairs:
    min_m: 0.5
    max_m: 6.0
    max_gap: 16
    rot_min_deg: 6.0
    rot_max_m: 6.0
    rot_prob: 0.4
    reverse_prob: 0.0
    include_static: true
    static_prob: 0.03
  pairs_per_epoch: 400
  val_pairs: 64
  augment: true
optim:
  batch_size: 4
  lr: 0.0002
  weight_decay: 0.0001
  lr_decay: 0.95
  grad_clip: 5.0
  epochs: 1000
  time_budget_min: 25
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_weight: 0.0
  match_ce_weight: 0.5
use_valid: true
init_from: models/bevdwpvo-cpu/model.pt
seed: 0
out: runs/ft07
checkpoint_every: 50
val_every: 50
log_every: 10
threads: 1
