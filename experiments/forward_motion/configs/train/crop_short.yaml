# Training-pair lever: crop_ft.yaml's stage with the pairs drawn as the held-out steps are (3 frames
# apart: 0-3.5 m, median 1.5 m) instead of 0.5-6 m: translation pool 0.3-3.5 m, rotation pool up to
# 3.5 m. The L1 pose loss is in metres, so 0.5-6 m pairs weigh the long pairs' errors most while the
# evaluation (and the pipeline's k-1 edges) sits at 1-2 m.
#   bevfg train experiments/forward_motion/configs/train/crop_short.yaml threads=1
init_from: runs/bevdwpvo-cpu-level_stage5/final.ckpt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true, attitude=given, image_width=640, image_height=96, crop_top=0.5]
data:
  train: ["data/sim/sequences/0?", "data/sim/sequences/1?"]
  val: ["data/sim/sequences/2?"]
  pairs: {min_m: 0.3, max_m: 3.5, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 3.5, rot_prob: 0.4}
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
out: runs/crop_short
checkpoint_every: 100
val_every: 0
