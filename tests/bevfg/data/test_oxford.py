"""Oxford Radar RobotCar reader against fixtures in the dataset's and the SDK's published formats."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bevfg import geometry as g
from bevfg.data import list_sequences, open_sequence
from bevfg.data.frames import xyzrpy_to_se3
from bevfg.data.oxford import bayer_to_rgb
from bevfg.errors import InputFileError, MissingFileError

T0 = 1547131046353776  # microseconds
INS_HEADER = (
    "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
    "velocity_north,velocity_east,velocity_down,roll,pitch,yaw"
)
MONO_REAR_EXTRINSICS = "-2.0582 0.0894 0.3675 -0.0119 -0.2498 3.1283"  # the SDK's extrinsics/mono_rear.txt
INS_EXTRINSICS = "-1.7132 0.1181 1.1948 -0.0125 0.0400 -0.0050"
G_CAMERA_IMAGE = "0 0 1 0\n1 0 0 0\n0 1 0 0\n0 0 0 1\n"
RGB = (200, 100, 30)
OMEGA = 0.2  # rad/s about z down: a right turn


def mosaic(rgb_img, pattern):
    """(H, W, 3) RGB -> (H, W) Bayer raw with the named top-left 2x2 pattern."""
    ch = {"r": 0, "g": 1, "b": 2}
    raw = np.zeros(rgb_img.shape[:2], np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        raw[dy::2, dx::2] = rgb_img[dy::2, dx::2, ch[pattern[k]]]
    return raw


def vehicle_motion(t):
    """Vehicle poses in NED: 5 m/s forward while turning right at OMEGA (FRD/NED axes)."""
    yaw0 = 0.7
    dx, dy = 5 * np.sin(OMEGA * t) / OMEGA, 5 * (1 - np.cos(OMEGA * t)) / OMEGA
    c, s = np.cos(yaw0), np.sin(yaw0)
    xyzrpy = np.c_[5735000 + c * dx - s * dy, 620000 + s * dx + c * dy, np.full_like(t, -110.0), 0 * t, 0 * t]
    return xyzrpy_to_se3(np.c_[xyzrpy, yaw0 + OMEGA * t])


def make_oxford(tmp_path, n=5, h=8, w=10, lut=None, missing_image=None, colour_png=False):
    root = tmp_path / "oxford"
    seq = root / "2019-01-10-14-36-48-radar-oxford-10k"
    ut = T0 + 62500 * np.arange(n)  # 16 Hz
    (seq / "mono_rear").mkdir(parents=True)
    (seq / "stereo" / "centre").mkdir(parents=True)
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = RGB
    for k, u in enumerate(ut):
        if k == missing_image:
            continue
        if colour_png:
            grad = np.repeat(np.repeat((np.arange(w) * 20).astype(np.uint8)[None, :, None], h, 0), 3, 2)
            cv2.imwrite(str(seq / "mono_rear" / f"{u}.png"), grad)
        else:
            cv2.imwrite(str(seq / "mono_rear" / f"{u}.png"), mosaic(img, "rggb"))
        cv2.imwrite(str(seq / "stereo" / "centre" / f"{u}.png"), mosaic(img, "gbrg"))
    (seq / "mono_rear.timestamps").write_text("".join(f"{u} 1\n" for u in ut))
    (seq / "stereo.timestamps").write_text("".join(f"{u} 1\n" for u in ut))
    # INS: the INS pose = vehicle pose @ T_vehicle_ins.
    ins_ut = T0 - 25000 + 12500 * np.arange(5 * n + 4) + 1000  # 80 Hz, 1 ms after every frame
    T_vehicle_ins = xyzrpy_to_se3(np.array(INS_EXTRINSICS.split(), dtype=float))
    T_ins = vehicle_motion((ins_ut - T0) * 1e-6) @ T_vehicle_ins
    rows = []
    for u, T in zip(ins_ut, T_ins, strict=True):
        R = T[:3, :3]
        roll, pitch, yaw = np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])
        n_, e_, d_ = T[:3, 3]
        rows.append(
            f"{u},INS_SOLUTION_GOOD,51.76,-1.26,110.0,{n_:.9f},{e_:.9f},{d_:.9f},30U,5,0,0,{float(roll)!r},{float(pitch)!r},{float(yaw)!r}"
        )
    (seq / "gps").mkdir()
    (seq / "gps" / "ins.csv").write_text(INS_HEADER + "\n" + "\n".join(rows) + "\n")
    # VO: each row is the pose of the source frame in the destination (previous) frame.
    vo_ut = ut
    rel = "1.000000,0.000000,0.000000,0.000000,0.000000,0.100000"
    vo = "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw\n"
    vo += "".join(f"{vo_ut[k + 1]},{vo_ut[k]},{rel}\n" for k in range(n - 1))
    (seq / "vo").mkdir()
    (seq / "vo" / "vo.csv").write_text(vo)
    # SDK folders beside the traversals.
    (root / "models").mkdir()
    (root / "models" / "mono_rear.txt").write_text(f"4.0 4.5 4.5 3.5\n{G_CAMERA_IMAGE}")
    (root / "models" / "stereo_narrow_left.txt").write_text(f"6.0 6.0 4.5 3.5\n{G_CAMERA_IMAGE}")
    if lut is not None:
        lut.astype(np.float64).tofile(root / "models" / "mono_rear_distortion_lut.bin")
    (root / "extrinsics").mkdir()
    (root / "extrinsics" / "mono_rear.txt").write_text(MONO_REAR_EXTRINSICS + "\n")
    (root / "extrinsics" / "ins.txt").write_text(INS_EXTRINSICS + "\n")
    return root, seq, ut


@pytest.mark.parametrize("pattern", ["rggb", "gbrg", "bggr", "grbg"])
def test_bayer_patterns(pattern):
    img = np.zeros((6, 8, 3), np.uint8)
    img[:] = RGB
    out = bayer_to_rgb(mosaic(img, pattern), pattern)
    np.testing.assert_array_equal(out[2:4, 2:6], img[2:4, 2:6], err_msg=pattern)


def test_oxford_layout_camera_and_images(tmp_path):
    root, seq_dir, ut = make_oxford(tmp_path)
    with pytest.warns(UserWarning, match="distortion_lut"):
        seq = open_sequence(seq_dir)
    assert seq.kind == "oxford" and len(seq) == 5
    np.testing.assert_allclose(seq.stamps, ut * 1e-6)
    np.testing.assert_allclose(seq.camera.K, [[4.0, 0, 4.5], [0, 4.5, 3.5], [0, 0, 1]])
    img = seq.image(0)
    assert img.shape == (8, 10, 3)
    np.testing.assert_array_equal(img[2:6, 2:8], np.broadcast_to(RGB, (4, 6, 3)))  # demosaiced RGGB
    # The rear camera looks backwards and down, ~1.13 m above the ground (1.5 - 0.3675).
    axis = seq.camera.T_body_cam[:3, 2]
    assert axis[0] < -0.9 and axis[2] < -0.2, axis
    assert seq.camera.T_body_cam[2, 3] == pytest.approx(1.5 - 0.3675)
    assert seq.camera.T_body_cam[0, 3] == pytest.approx(-2.0582)
    assert seq.camera.T_body_cam[1, 3] == pytest.approx(-0.0894)  # right of the stereo camera
    assert seq.wheel is None and seq.imu is None
    stereo = open_sequence(seq_dir, camera="stereo/centre", undistort=False)
    np.testing.assert_array_equal(stereo.image(1)[2:6, 2:8], np.broadcast_to(RGB, (4, 6, 3)))  # GBRG
    np.testing.assert_allclose(stereo.camera.T_body_cam[:3, :3], g.R_BODY_CAM, atol=1e-12)  # vehicle frame
    assert list_sequences(root) == [seq_dir]


def test_oxford_ins_ground_truth_conversion(tmp_path):
    _, seq_dir, ut = make_oxford(tmp_path)
    seq = open_sequence(seq_dir, undistort=False)
    assert seq.gt_valid.all()
    # INS samples are 1 ms after the frames: the truth is the vehicle motion at t + 1 ms,
    # turning right (negative yaw in ours), y flipped; the INS lever arm is removed.
    t = (ut - T0) * 1e-6 + 0.001
    xyt = g.se2_xyt(seq.gt_se2)
    expect = np.c_[5 * np.sin(OMEGA * t) / OMEGA, -5 * (1 - np.cos(OMEGA * t)) / OMEGA, -OMEGA * t]
    T_exp = g.se2_relative(g.se2(*expect[0]), g.se2(expect[:, 0], expect[:, 1], expect[:, 2]))
    np.testing.assert_allclose(xyt, g.se2_xyt(T_exp), atol=1e-6)
    assert xyt[-1, 2] < 0
    # Tolerance: 1 ms offset is rejected by a 0.5 ms tolerance.
    strict = open_sequence(seq_dir, undistort=False, gt_tolerance=0.0005)
    assert not strict.gt_valid.any() and strict.gt_trajectory().poses.shape == (0, 3, 3)


def test_oxford_vo_chain(tmp_path):
    _, seq_dir, _ = make_oxford(tmp_path)
    seq = open_sequence(seq_dir, undistort=False, gt_source="vo")
    xyt = g.se2_xyt(seq.gt_se2)
    # Each step: 1 m forward then a 0.1 rad right turn (FRD) -> ours: +x, then -0.1 rad.
    T_exp = np.stack([np.linalg.matrix_power(g.se2(1.0, 0.0, -0.1), k) for k in range(5)])
    np.testing.assert_allclose(xyt, g.se2_xyt(T_exp), atol=1e-9)
    assert len(seq.extras["vo"]["t"]) == 5


def test_oxford_lut_undistortion_and_missing_images(tmp_path):
    h, w = 8, 10
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    lut = np.stack([np.clip(u + 1, 0, w - 1).reshape(-1), v.reshape(-1)])  # distorted x = u + 1
    _, seq_dir, _ = make_oxford(tmp_path, lut=lut, missing_image=2, colour_png=True)
    seq = open_sequence(seq_dir)
    assert len(seq) == 4 and any("not on disk" in n for n in seq.notes)
    img = seq.image(0)
    assert img[0, 3, 0] == 4 * 20 and img[0, 0, 0] == 20  # shifted one pixel by the LUT


def test_oxford_errors(tmp_path):
    root, seq_dir, _ = make_oxford(tmp_path)
    (root / "extrinsics" / "ins.txt").write_text("1 2 3\n")
    with pytest.raises(InputFileError, match=r"ins\.txt:1.*6 numbers"):
        open_sequence(seq_dir, undistort=False)
    (root / "extrinsics" / "ins.txt").write_text(INS_EXTRINSICS + "\n")
    (root / "models" / "mono_rear.txt").write_text("4 4 4\n")
    with pytest.raises(InputFileError, match=r"mono_rear\.txt.*fx fy cx cy"):
        open_sequence(seq_dir, undistort=False)
    (root / "models" / "mono_rear.txt").unlink()
    with pytest.raises(MissingFileError, match=r"mono_rear\.txt"):
        open_sequence(seq_dir, undistort=False)
    (root / "models" / "mono_rear.txt").write_text(f"4.0 4.5 4.5 3.5\n{G_CAMERA_IMAGE}")
    ins = seq_dir / "gps" / "ins.csv"
    ins.write_text(ins.read_text().replace("northing,", "north,", 1))
    with pytest.raises(InputFileError, match=r"ins\.csv:1.*northing"):
        open_sequence(seq_dir, undistort=False)
    (seq_dir / "mono_rear.timestamps").write_text(f"{T0} 1\nabc 1\n")
    with pytest.raises(InputFileError, match=r"mono_rear\.timestamps:2"):
        open_sequence(seq_dir, undistort=False)
    with pytest.raises(ValueError, match="unknown RobotCar camera"):
        open_sequence(seq_dir, camera="mono_front")
