# Depth-supervision lever: the shipped model fine-tuned with a BEVDepth-style depth cross-entropy
# (optim.depth_weight) against the simulator's rendered depth (depth_2/ maps). Compare with
# configs/train/bevdwpvo-cpu-level_stage1.yaml: same init, data, steps and lr schedule, no depth loss.
#   bevfg sim --preset train --out data/sim_depth depth=true     # the training worlds, with depth maps
#   bevfg train experiments/forward_motion/configs/train/depth_ft.yaml
init_from: models/bevdwpvo-cpu/model.pt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true]
data:
  train: ["data/sim_depth/sequences/0?", "data/sim_depth/sequences/1?"]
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
  max_steps: 1200
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
  depth_weight: 1.0
seed: 0
out: runs/depth_ft
checkpoint_every: 100
val_every: 0
