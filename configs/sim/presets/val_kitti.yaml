# Validation set with KITTI odometry's left grey camera (1226x370 K scaled to 640x193, level, 1.65 m,
# grey) and the full look: sun cast shadows, camera effects, clearer air and mostly sunny days as in
# KITTI. 2 worlds of 250 frames. Seeds 4100+ (disjoint from every other preset).
count: 2
seed0: 4100
name0: 60
sim:
  frames: 250
  camera:
    preset: kitti_gray
  render:
    haze_m: [350.0, 1500.0]
    overcast_prob: 0.2
    dusk_prob: 0.1
    shadows: true
  effects:
    enabled: true
