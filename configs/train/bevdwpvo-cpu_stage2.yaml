# models/bevdwpvo-cpu, stage 2 of 2 (the last): stage 1's weights fine-tuned 1008 steps at lr 2e-4,
# GKP/GCT off.
#   bevfg train bevdwpvo-cpu_stage1 && bevfg train bevdwpvo-cpu_stage2
#   python scripts/finalize_model.py --run runs/bevdwpvo-cpu_stage2 --out models/mine
init_from: runs/bevdwpvo-cpu_stage1/final.ckpt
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
  lr: 0.0002
  weight_decay: 0.0001
  lr_decay: 0.95
  grad_clip: 5.0
  epochs: 1000
  max_steps: 1008
  alpha: 10.0
  gkp_steps: 0
  gct_steps: 0
  match_ce_weight: 0.5
seed: 0
out: runs/bevdwpvo-cpu_stage2
checkpoint_every: 100
val_every: 0
