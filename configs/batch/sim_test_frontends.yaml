# Every front end on the simulator's test seeds (30-33, never seen in training), same graph,
# same metrics, every 3rd frame (the shipped models' recommended stride; ~3 m steps):
#   bevfg sim --preset test --out data/sim          # if data/sim has no test sequences yet
#   bevfg batch configs/batch/sim_test_frontends.yaml --workers 2
# The table is docs/baselines.md's; each job's report.md is under OUT/<variant>/<sequence>/.
out: runs/sim_test_frontends
sequences:
  - data/sim/sequences/30
  - data/sim/sequences/31
  - data/sim/sequences/32
  - data/sim/sequences/33
variants:
  bev-dwpvo: {frontend: bev-dwpvo, model: models/bevdwpvo-cpu, stride: 3, plots: false}  # images only
  bev-dwpvo-level: {frontend: bev-dwpvo, model: models/bevdwpvo-cpu-level, stride: 3, plots: false}  # + gyro attitude
  bev-dwpvo-ground: {frontend: bev-dwpvo-ground, stride: 3, plots: false}  # levelled + ground tracker
  bev-regress: {frontend: bev-regress, backend: torch, stride: 3, plots: false}  # shipped without ONNX (size)
  ipm: {frontend: ipm, stride: 3, plots: false}
  ipm-level: {frontend: ipm-level, stride: 3, plots: false}  # + gyro attitude, as bev-dwpvo-level
  classic: {frontend: classic, stride: 3, plots: false}
