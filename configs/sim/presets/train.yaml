# Training set: 20 different worlds of 250 frames (25 s at 10 Hz). Seeds 1000+.
count: 20
seed0: 1000
name0: 0
sim:
  frames: 250
