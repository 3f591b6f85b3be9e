# First stage of the shipped model models/bevdwpvo-cpu (the study's cpu_v3_long row; shipped_ft.yaml is the second):
# cpu_sim plus the forward-motion levers, 3689 optimiser steps. Reproduce with:
#   bevfg train shipped && bevfg train shipped_ft   (then scripts/finalize_model.py --run runs/shipped_ft)
# (the first-stage run: the study's cpu_v3, 1037 steps in 38 min, resumed on 1 thread beside other
# runs to a 135-min step-time budget, which ended at step 3689.)
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true]
data:
  train: ["data/sim/sequences/0?", "data/sim/sequences/1?"]
  val: ["data/sim/sequences/2?"]
  pairs: {min_m: 0.5, max_m: 6.0, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 6.0, rot_prob: 0.4}
  pairs_per_epoch: 2000
  val_pairs: 64
  augment: true
optim:
  batch_size: 4
  lr: 0.001
  weight_decay: 0.0001
  lr_decay: 0.95
  grad_clip: 5.0
  epochs: 1000
  max_steps: 3689
  alpha: 10.0
  gkp_steps: 300
  gct_steps: 150
  match_ce_weight: 0.5
seed: 0
out: runs/shipped
checkpoint_every: 100
val_every: 400
