# Which front end should be the default where a three-axis gyro exists: the levelled network
# (bev-dwpvo with models/bevdwpvo-cpu-level) or bev-dwpvo-ground (the same model, its steps'
# forward motion refined by the ground tracker, the lateral motion from the no-slip model).
# Twelve worlds never used for any choice (seeds 4000-4011), the test worlds and the demo world;
# visual only, and with the wheel and the gyro's yaw rate fused. Every 3rd frame.
#   bevfg sim --preset test --out data/sim_extra preset.seed0=4000 preset.name0=40 preset.count=12
#   bevfg sim --preset test --out data/sim && bevfg sim --preset demo --out data/sim
#   bevfg batch experiments/forward_motion/configs/batch/sim_default_choice.yaml --workers 2
# The table is experiments/forward_motion/NOTES.md's (§§24-25).
out: runs/sim_default_choice
sequences:
  - data/sim_extra/sequences/40
  - data/sim_extra/sequences/41
  - data/sim_extra/sequences/42
  - data/sim_extra/sequences/43
  - data/sim_extra/sequences/44
  - data/sim_extra/sequences/45
  - data/sim_extra/sequences/46
  - data/sim_extra/sequences/47
  - data/sim_extra/sequences/48
  - data/sim_extra/sequences/49
  - data/sim_extra/sequences/50
  - data/sim_extra/sequences/51
  - data/sim/sequences/30
  - data/sim/sequences/31
  - data/sim/sequences/32
  - data/sim/sequences/33
  - data/sim/sequences/90
variants:
  levelled: {model: models/bevdwpvo-cpu-level, stride: 3, plots: false}
  ground: {frontend: bev-dwpvo-ground, stride: 3, plots: false}
  levelled+wheel+gyro: {model: models/bevdwpvo-cpu-level, stride: 3, plots: false, wheel: auto, imu: auto, graph: wheel_gyro}
  ground+wheel+gyro: {frontend: bev-dwpvo-ground, stride: 3, plots: false, wheel: auto, imu: auto, graph: wheel_gyro}
