# Control for the training-pair lever: the ground-crop levelled model (bevdwpvo-cpu-level_stage5,
# shipped as models/bevdwpvo-cpu-level) trained on with its own pair distribution
# (0.5-6 m, 40 % rotation pool up to 6 m), 100 wall-clock minutes at lr 1e-4 decaying 0.7 per
# 500-step epoch; run beside crop_short.yaml on one thread each.
#   bevfg train experiments/forward_motion/configs/train/crop_ft.yaml threads=1
init_from: runs/bevdwpvo-cpu-level_stage5/final.ckpt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true, attitude=given, image_width=640, image_height=96, crop_top=0.5]
data:
  train: ["data/sim/sequences/0?", "data/sim/sequences/1?"]
  val: ["data/sim/sequences/2?"]
  pairs: {min_m: 0.5, max_m: 6.0, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 6.0, rot_prob: 0.4}
  pairs_per_epoch: 2000
  val_pairs: 64
  augment: true
optim:
  batch_size: 4
  lr: 0.0001
  weight_decay: 0.0001
  lr_decay: 0.7
  grad_clip: 5.0
  epochs: 1000
  max_steps: 5000
  time_budget_min: 100
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
seed: 0
out: runs/crop_ft
checkpoint_every: 100
val_every: 0
