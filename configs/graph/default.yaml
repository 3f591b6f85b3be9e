# Sliding-window Pose2 graph, visual edges only (GraphConfig in graph/config.py; units m, rad, s).
window: 20              # frames in the fixed-lag window
max_visual_edges: 3     # K visual edges per new frame (k-1, k-2, k-3 when offered)
smoother: incremental   # incremental (iSAM2) | batch (LM over the window)
relinearize_threshold: 0.01
batch_max_iterations: 100
prior_sigma: [0.001, 0.001, 0.0001]
bridge_sigma: [2.0, 1.0, 0.2]
record_covariance: false
outputs: estimate       # online/fixed-lag outputs: estimate (each frame's own) | chained (the solves' steps; docs/graph.md)
visual:
  kernel: huber         # none | huber | cauchy
  kernel_param: 3.0     # threshold on the whitened residual norm, sigmas
  inflation: 1.0
  sigma_floor: [0.005, 0.005, 0.0005]
  default_sigma: [0.10, 0.05, 0.01]
sensors:
  visual: true
  wheel: false
  gyro: false
  wheel_bridges_gaps: true
