# The image-only and the levelled shipped model (each frame lifted at the gyro's pitch and roll)
# on the simulator's test seeds (30-33), every 3rd frame, visual only and with wheel fusion, and the
# levelled model with its steps' forward motion refined by the ground tracker (bev-dwpvo-ground):
#   bevfg sim --preset test --out data/sim          # if data/sim has no test sequences (3-axis imu.csv)
#   bevfg batch configs/batch/sim_test_levelled.yaml --workers 2
# The table is docs/training.md's ("The levelled model").
out: runs/sim_test_levelled
sequences:
  - data/sim/sequences/30
  - data/sim/sequences/31
  - data/sim/sequences/32
  - data/sim/sequences/33
variants:
  image-only: {model: models/bevdwpvo-cpu, stride: 3, plots: false}
  levelled: {model: models/bevdwpvo-cpu-level, stride: 3, plots: false}
  image-only+wheel: {model: models/bevdwpvo-cpu, stride: 3, plots: false, wheel: auto}
  levelled+wheel: {model: models/bevdwpvo-cpu-level, stride: 3, plots: false, wheel: auto}
  levelled+ground: {frontend: bev-dwpvo-ground, stride: 3, plots: false}  # forward motion refined by the ground tracker
  levelled+ground+wheel: {frontend: bev-dwpvo-ground, stride: 3, plots: false, wheel: auto}
