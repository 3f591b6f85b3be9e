# Test set: 4 worlds of 350 frames. Seeds 3000+ (disjoint from train/val/demo).
count: 4
seed0: 3000
name0: 30
sim:
  frames: 350
