# Demo sequence: one world of 300 frames. Seed 9000 is never used for training.
count: 1
seed0: 9000
name0: 90
sim:
  frames: 300
  depth: true
