# NCLT Ladybug3 forward camera (Cam5), undistorted and cropped/resized to a landscape 384x224
# as the paper's input. APPROXIMATE nominal values: the NCLT reader's calibration wins at run time.
name: nclt
width: 384
height: 224
fx: 200.0
fy: 200.0
cx: 191.5
cy: 111.5
height_m: 1.5
pitch_deg: 0.0
yaw_deg: 0.0
source: "approximate (no NCLT calibration in this checkout): ~88 deg HFOV at 384x224, mast height ~1.5 m"
