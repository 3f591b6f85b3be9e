# Ground-truth lever: crop_ft.yaml's stage, unchanged, on the levelled labels. The reader now
# levels a flat simulator world's poses on its ground plane (bevfg.geometry.ground_plane_frame);
# crop_ft ran on the labels the simulator wrote, pitched and rolled by its first frame's jitter
# (0.03-0.22 deg). Same init, pairs, lr, budget and thread count as crop_ft, so the two rows differ
# only in the attitude and pose labels.
#   bevfg train experiments/forward_motion/configs/train/crop_lvl.yaml threads=1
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
out: runs/crop_lvl
checkpoint_every: 100
val_every: 0
