# models/bevregress-cpu: the paper's "BEV + CNNs + MLPs" baseline (front end `bev-regress`,
# docs/baselines.md): bevdwpvo-cpu_stage1's BEV encoder (without centred descriptors) with a CNN+MLP
# pose regressor instead of keypoints, soft matching and weighted Procrustes. Same data, pairs and
# optimiser; 1037 steps.
#   bevfg train bevregress-cpu && python scripts/finalize_model.py --run runs/bevregress-cpu --out models/mine
network: cpu
network_overrides: [bev_norm=mass, input_highpass=true, pose_head=regress]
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
  max_steps: 1037  # the steps bevdwpvo-cpu_stage1 had taken in its first 38 minutes
  alpha: 10.0
seed: 0
out: runs/bevregress-cpu
checkpoint_every: 100
val_every: 400
