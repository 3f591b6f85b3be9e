# models/bevdwpvo-cpu-level, stage 1 of 5: the image-only shipped model fine-tuned 1200 more steps
# at lr 1e-4 decaying 0.7 per 500-step epoch (nominal mount, 320x96).
#   bevfg train bevdwpvo-cpu-level_stage1   # then _stage2 ... _stage5, each from the previous one's run
init_from: models/bevdwpvo-cpu/model.pt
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
seed: 0
out: runs/bevdwpvo-cpu-level_stage1
checkpoint_every: 100
val_every: 0
