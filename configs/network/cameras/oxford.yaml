# Oxford Radar RobotCar rear monocular camera (mono_rear, Grasshopper2), undistorted, resized to the
# paper's 640x320 input; rear facing (yaw 180 deg). APPROXIMATE nominal values: the Oxford
# reader's calibration (RobotCar SDK models/extrinsics) wins at run time.
name: oxford
width: 640
height: 320
fx: 250.0
fy: 250.0
cx: 319.5
cy: 159.5
height_m: 1.5
pitch_deg: 5.0
yaw_deg: 180.0
x_m: -0.5
source: "approximate (no RobotCar calibration in this checkout): ~104 deg HFOV, rear, ~1.5 m high"
