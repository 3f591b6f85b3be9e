# The image-only model fine-tuned for KITTI's left grey camera on the simulator's KITTI-camera renders
# plus real labelled clips (docs/training.md, "Real footage"). The model is built for the first real
# clip's camera (data.camera, level, 1.65 m); the renders (640x193, the same K scaled) and the raw
# recording (another K) are warped into it by the rotation-only homography (network/warp.py).
# 60 % of the pairs come from the renders, 20 % from each real clip; at every validation the model is
# scored at each clip's own camera on pairs 3, 6 and 9 frames apart (real_val.csv).
#   bevfg sim --preset train_kitti --out data/sim/kitti && bevfg sim --preset val_kitti --out data/sim/kitti
#   ln -s /path/to/kitti07_snippet data/kitti07_snippet   # ... the clips named below (or override data.train)
#   bevfg train cpu_real && bevfg export runs/cpu_real/final.ckpt --out models/mine
init_from: models/bevdwpvo-cpu/model.pt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true]
data:
  train:
    - "data/sim/kitti/sequences/4?"
    - data/kitti07_snippet
    - data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync
  weights: [0.6, 0.2, 0.2]
  camera: data/kitti07_snippet
  val: ["data/sim/kitti/sequences/6?"]
  real_val:
    - data/kitti06_snippet
    - data/kitti07_snippet
    - data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync
  real_val_gaps: [3, 6, 9]
  real_val_frames: 24
  pairs: {min_m: 0.5, max_m: 6.0, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 6.0, rot_prob: 0.4}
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
  match_ce_weight: 0.5
seed: 0
out: runs/cpu_real
checkpoint_every: 50
val_every: 100
threads: 1
