# The simulator's default camera (bevfg/sim/config.py CameraConfig): 640x192, 82 deg HFOV,
# 1.65 m high, pitched 3 deg down, forward facing. fx = 320 / tan(41 deg).
name: sim
width: 640
height: 192
fx: 368.12
fy: 368.12
cx: 319.5
cy: 95.5
height_m: 1.65
pitch_deg: 3.0
yaw_deg: 0.0
source: "bevfg.sim CameraConfig defaults (width 640, height 192, hfov_deg 82, pitch_deg 3, height_m 1.65)"
