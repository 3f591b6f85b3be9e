# Validation set: 4 worlds of 250 frames. Seeds 2000+ (disjoint from train/test/demo).
count: 4
seed0: 2000
name0: 20
sim:
  frames: 250
