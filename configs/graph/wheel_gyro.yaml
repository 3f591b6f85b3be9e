# Visual edges + wheel odometry + gyro yaw increments with an estimated bias state.
window: 20
max_visual_edges: 3
smoother: incremental
visual:
  kernel: huber
  kernel_param: 3.0
wheel:
  sigma_along: 0.02
  sigma_lateral: 0.05     # m/sqrt(m): KITTI's body origin is not on the rear axle
  sigma_yaw_per_m: 0.002
  sigma_yaw_per_rad: 0.05
  scale_model: state      # estimate one scale state S (allowance: inflate each increment)
  scale_error: 0.02       # prior sigma of the scale state
gyro:
  noise_density: 0.001     # rad/s/sqrt(Hz)
  bias_model: state        # none | allowance | state
  bias_sigma: 0.005        # rad/s, prior on the first bias state
  bias_random_walk: 0.0001 # rad/s/sqrt(s)
  sigma_floor: 0.0001      # rad
  max_gap: 0.5             # s
sensors:
  visual: true
  wheel: true
  gyro: true
