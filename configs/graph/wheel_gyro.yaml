# Visual edges + wheel odometry + gyro yaw increments with an estimated gyro bias state.
# The bias state keeps an uncalibrated gyro (the simulator's: bias std 0.003 rad/s) from
# turning the heading; bias_model: allowance treats the bias as white noise per interval
# and suits only a calibrated gyro (bias well under bias_sigma; docs/graph.md, "The gyro bias").
window: 20
max_visual_edges: 3
smoother: incremental
outputs: chained        # the bias state bends the past each solve: the outputs chain the steps (docs/graph.md)
visual:
  kernel: huber
  kernel_param: 3.0
wheel:
  sigma_along: 0.02
  sigma_lateral: 0.05     # m/sqrt(m): KITTI's body origin is not on the rear axle
  sigma_yaw_per_m: 0.1    # rad/sqrt(m): the yaw is the gyro's; the wheels' left/right asymmetry
                          # (a systematic few mrad per metre) would pull the bias state (docs/graph.md)
  sigma_yaw_per_rad: 0.05
  scale_model: state      # estimate one scale state S (allowance: inflate each increment)
  scale_error: 0.02       # prior sigma of the scale state
gyro:
  noise_density: 0.0005    # rad/s/sqrt(Hz): the simulator's 2e-4, KITTI's OXTS 4e-4 (docs/graph.md)
  bias_model: state        # none | allowance | state
  bias_sigma: 0.005        # rad/s: the bias bound (allowance), the first state's prior (state)
  bias_random_walk: 0.0002 # rad/s/sqrt(s), bias_model: state only (the simulator's)
  sigma_floor: 0.0001      # rad
  max_gap: 0.5             # s
sensors:
  visual: true
  wheel: true
  gyro: true
