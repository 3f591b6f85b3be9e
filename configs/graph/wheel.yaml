# Visual edges + wheel odometry between factors (2 % scale-error allowance).
window: 20
max_visual_edges: 3
smoother: incremental
visual:
  kernel: huber
  kernel_param: 3.0
wheel:
  sigma_along: 0.02       # m/sqrt(m)
  sigma_lateral: 0.01     # m/sqrt(m)
  sigma_yaw_per_m: 0.002  # rad/sqrt(m)
  sigma_yaw_per_rad: 0.05 # rad/sqrt(rad)
  scale_error: 0.02       # 1-sigma systematic scale error allowance
  sigma_floor: [0.002, 0.002, 0.0002]
  max_gap: 0.5            # s
sensors:
  visual: true
  wheel: true
  gyro: false
