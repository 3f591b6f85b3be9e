# Mirror lever: crop_ft.yaml's stage, unchanged, with half the training pairs mirrored left-right
# (network.mirror): every simulated world keeps its traffic on the right, and the per-world
# systematic turn of the levelled model is what its chains drift with (NOTES.md, "A vehicle's motion
# model and the near ground"). Same init, pairs, lr, budget and thread count as crop_lvl (its control:
# crop_ft's stage on the ground-levelled labels the reader now gives), so the two rows differ only in
# the mirrored pairs.
#   bevfg train experiments/forward_motion/configs/train/crop_mirror.yaml threads=1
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
  mirror_prob: 0.5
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
out: runs/crop_mirror
checkpoint_every: 100
val_every: 0
