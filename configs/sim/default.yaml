# Default simulator settings: every key of bevfg.sim.config.SimConfig may be set here.
frames: 300
camera_rate_hz: 10.0
depth: false
camera:
  # width: 640, height: 192, hfov_deg: 82.0, height_m: 1.65, pitch_deg: 3.0 and grey: false are the
  # defaults; left unset here so that a camera.preset (camera.preset=kitti_gray) can give its own
  facing: forward
  preset: none

