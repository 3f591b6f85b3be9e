# Visual edges + wheel odometry between factors with an estimated wheel scale state.
window: 20
max_visual_edges: 3
smoother: incremental
visual:
  kernel: huber
  kernel_param: 3.0
wheel:
  sigma_along: 0.02       # m/sqrt(m)
  sigma_lateral: 0.05     # m/sqrt(m): KITTI's body origin is not on the rear axle
  sigma_yaw_per_m: 0.01   # rad/sqrt(m): covers a left/right wheel-scale asymmetry (docs/graph.md)
  sigma_yaw_per_rad: 0.05 # rad/sqrt(rad)
  scale_model: state      # estimate one scale state S (allowance: inflate each increment)
  scale_error: 0.02       # prior sigma of the scale state
  sigma_floor: [0.002, 0.002, 0.0002]
  max_gap: 0.5            # s
sensors:
  visual: true
  wheel: true
  gyro: false
