# KITTI odometry left grayscale camera (P0) of sequences 04-12, 1226x370, 1.65 m high, level.
name: kitti
width: 1226
height: 370
fx: 707.0912
fy: 707.0912
cx: 601.8873
cy: 183.1104
height_m: 1.65
pitch_deg: 0.0
yaw_deg: 0.0
source: "P0 of ../shared/data/kitti06_snippet/calib.txt; camera height 1.65 m (KITTI setup)"
