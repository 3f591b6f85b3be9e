# models/bevdwpvo-cpu, stage 1 of 2: the cpu network with the forward-motion levers (mass-normalised,
# centred BEV; centred descriptors; high-pass input; match cross-entropy), trained from scratch on the
# simulator's 20 training worlds, 3689 optimiser steps at lr 1e-3 (GKP 300 / GCT 150 steps).
#   bevfg train bevdwpvo-cpu_stage1 && bevfg train bevdwpvo-cpu_stage2
#   python scripts/finalize_model.py --run runs/bevdwpvo-cpu_stage2 --out models/mine
# (The shipped run trained 1037 steps in 38 min, then was resumed on 1 thread beside other runs to a
# 135-min step-time budget, which ended at step 3689; the step count is pinned here.)
# Data: bevfg sim --preset train --out data/sim ; bevfg sim --preset val --out data/sim
# (train = sequences 00-19, seeds 1000+; val = 20-23, seeds 2000+; test 30-33 is never read here)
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
out: runs/bevdwpvo-cpu_stage1
checkpoint_every: 100
val_every: 400
