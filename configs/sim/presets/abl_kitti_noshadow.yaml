# Ablation set for train_kitti: no sun cast shadows (render.shadows: false). The same 3 worlds
# (seeds 4200-4202, 200 frames) in every
# abl_kitti_* preset, so that the sets differ only in the switch named here.
count: 3
seed0: 4200
name0: 73
sim:
  frames: 200
  camera:
    preset: kitti_gray
    grey: true
  render:
    haze_m: [350.0, 1500.0]
    overcast_prob: 0.2
    dusk_prob: 0.1
    shadows: false
  effects:
    enabled: true
