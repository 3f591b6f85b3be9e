# New-look renders + real clips: the shipped image-only model fine-tuned at KITTI's camera on the
# simulator's KITTI-camera renders (the worlds rendered when the run started; half the pairs) plus
# KITTI 07 frames 0-159 and the raw drive 0001 (a quarter each; the raw drive's frames and the renders
# warped into the 07 camera). Validation: KITTI 06 frames 0-50 (held out; val.csv) and real_val on all
# three. Stopped by wall clock (last.ckpt every 10 steps).
init_from: models/bevdwpvo-cpu/model.pt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true]
data:
  train: ["data/sim/kitti/sequences/4?", data/kitti07_snippet, data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync]
  weights: [0.5, 0.25, 0.25]
  camera: data/kitti07_snippet
  val: [data/kitti06_snippet]
  real_val: [data/kitti06_snippet, data/kitti07_snippet, data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync]
  pairs: {min_m: 0.5, max_m: 6.0, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 6.0, rot_prob: 0.4}
  pairs_per_epoch: 400
  val_pairs: 32
  augment: true
optim:
  batch_size: 4
  lr: 0.0002
  lr_decay: 0.95
  epochs: 1000
  time_budget_min: 75
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
seed: 0
out: runs/renders_real
checkpoint_every: 10
val_every: 50
threads: 1
