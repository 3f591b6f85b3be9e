# Visual edges + wheel odometry + gyro yaw increments with a bounded-bias allowance.
# bias_model: state (a bias state B(k)) suits logs where something fixes the bias (a
# standstill, an absolute heading); with relative yaw sources only it is barely observable
# and the online output swings with each update of its estimate (docs/graph.md).
window: 20
max_visual_edges: 3
smoother: incremental
visual:
  kernel: huber
  kernel_param: 3.0
wheel:
  sigma_along: 0.02
  sigma_lateral: 0.05     # m/sqrt(m): KITTI's body origin is not on the rear axle
  sigma_yaw_per_m: 0.01   # rad/sqrt(m): covers a left/right wheel-scale asymmetry (docs/graph.md)
  sigma_yaw_per_rad: 0.05
  scale_model: state      # estimate one scale state S (allowance: inflate each increment)
  scale_error: 0.02       # prior sigma of the scale state
gyro:
  noise_density: 0.001     # rad/s/sqrt(Hz)
  bias_model: allowance    # none | allowance | state
  bias_sigma: 0.005        # rad/s: the bias bound (allowance), the first state's prior (state)
  bias_random_walk: 0.0001 # rad/s/sqrt(s), bias_model: state only
  sigma_floor: 0.0001      # rad
  max_gap: 0.5             # s
sensors:
  visual: true
  wheel: true
  gyro: true
