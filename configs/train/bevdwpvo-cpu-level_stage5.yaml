# models/bevdwpvo-cpu-level, stage 5 of 5 (the last): stage 4's weights fed only the bottom half of the
# simulator's native 640x192 image (crop_top 0.5: the rows below the optical axis, where the ground
# from 31 m in to the nearest visible 5.2 m lies, the whole BEV range) at native resolution, 640x96.
# 90 wall-clock minutes at lr 2e-4 decaying 0.7 per 500-step epoch (2378 steps on two threads),
# frames lifted at the true attitude.
#   bevfg train bevdwpvo-cpu-level_stage5 threads=2
#   python scripts/finalize_model.py --run runs/bevdwpvo-cpu-level_stage5 --out models/mine --threads 2
init_from: runs/bevdwpvo-cpu-level_stage4/final.ckpt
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
  lr: 0.0002
  weight_decay: 0.0001
  lr_decay: 0.7
  grad_clip: 5.0
  epochs: 1000
  max_steps: 5000
  time_budget_min: 90
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
seed: 0
out: runs/bevdwpvo-cpu-level_stage5
checkpoint_every: 100
val_every: 0
