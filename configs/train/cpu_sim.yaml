# The cpu network config trained from scratch on the simulator's training seeds: the base
# recipe for a new model on CPU (the forward-motion study's variants cpu, cpu_ukvw,
# cpu_noprior and cpu_v3 add their overrides to it).
#   bevfg train cpu_sim
# Data: bevfg sim --preset train --out data/sim ; bevfg sim --preset val --out data/sim
# (train = sequences 00-19, seeds 1000+; val = 20-23, seeds 2000+; test 30-33 is never read here)
network: cpu
data:
  train: ["data/sim/sequences/0?", "data/sim/sequences/1?"]
  val: ["data/sim/sequences/2?"]
  pairs:
    min_m: 0.5          # pairs 0.5-6 m apart: the pipeline matches frames k-1..k-K at stride 2
    max_m: 6.0
    max_gap: 16
    rot_min_deg: 6.0
    rot_max_m: 6.0
    rot_prob: 0.4
    reverse_prob: 0.0
  pairs_per_epoch: 2000
  val_pairs: 64
  augment: true
optim:
  batch_size: 4
  lr: 0.001            # from scratch on CPU: 10x the paper's rate (paper: 1e-4 for 50 epochs on a GPU)
  weight_decay: 0.0001
  lr_decay: 0.95
  grad_clip: 5.0
  epochs: 1000
  time_budget_min: 55
  alpha: 10.0
  gkp_steps: 300
  gct_steps: 150
seed: 0
out: runs/cpu_sim
checkpoint_every: 100
val_every: 400
log_every: 10
