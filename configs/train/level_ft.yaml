# Attitude lever (issue 11), oracle form: shipped_ft3.yaml's stage (from shipped_ft2.yaml's result, lr 3e-4
# decaying 0.7 per 500-step epoch, 1500 steps) with every frame lifted at its true body pitch and roll
# (network attitude: given; from the simulator's ground truth, as an INS would give it). Its control
# is cpu_v3_ft3 (the same stage at the nominal mount). Chain: bevfg train shipped_ft2 && bevfg train level_ft.
#   bevfg train level_ft
init_from: runs/ft2/final.ckpt
network: cpu
network_overrides: [bev_norm=mass, desc_center=true, input_highpass=true, attitude=given]
data:
  train: ["data/sim/sequences/0?", "data/sim/sequences/1?"]
  val: ["data/sim/sequences/2?"]
  pairs: {min_m: 0.5, max_m: 6.0, max_gap: 16, rot_min_deg: 6.0, rot_max_m: 6.0, rot_prob: 0.4}
  pairs_per_epoch: 2000
  val_pairs: 64
  augment: true
optim:
  batch_size: 4
  lr: 0.0003
  weight_decay: 0.0001
  lr_decay: 0.7
  grad_clip: 5.0
  epochs: 1000
  max_steps: 1500
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
seed: 0
out: runs/level_ft
checkpoint_every: 100
val_every: 0
