# Every front end on the shared real KITTI clips, raw and smoothed, devkit 3-D and planar
# figures (docs/results.md, "Real footage"):
#   bevfg batch configs/batch/real_kitti.yaml --workers 2
# The clips live in ../shared/data beside the repository (see docs/data.md for the layouts):
# kitti06_snippet (51 frames, straight), kitti07_snippet (160 frames, two ~90° turns), and the
# KITTI raw drive 2011_09_26_0001 (108 frames) — the raw drive also with its own IMU.
# Each job's report.md is under OUT/<variant>/<sequence>/.
out: runs/real_kitti
sequences:
  - ../../../shared/data/kitti06_snippet
  - ../../../shared/data/kitti07_snippet
  - ../../../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync
variants:
  auto: {plots: false}                                     # the default: what `bevfg run` picks
  mono-ground: {frontend: mono-ground, plots: false}
  ipm: {frontend: ipm, plots: false}
  classic: {frontend: classic, plots: false}               # no metric scale of its own
  bev-dwpvo: {frontend: bev-dwpvo, model: models/bevdwpvo-cpu, plots: false}
  bev-regress: {frontend: bev-regress, backend: torch, plots: false}
  # With the drive's IMU (KITTI odometry has none):
  auto+imu: {imu: auto, plots: false, sequences: [drive_0001_sync]}
  mono-ground+imu: {frontend: mono-ground, imu: auto, plots: false, sequences: [drive_0001_sync]}
  ipm-level+imu: {frontend: ipm-level, imu: auto, plots: false, sequences: [drive_0001_sync]}
  bev-dwpvo-ground+imu: {frontend: bev-dwpvo-ground, imu: auto, plots: false, sequences: [drive_0001_sync]}
