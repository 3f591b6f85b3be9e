"""KITTI odometry, the real KITTI snippet, the simulator layout and KITTI raw OXTS packets."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest
import yaml

from bevfg import geometry as g
from bevfg.data import list_sequences, open_sequence, read_oxts
from bevfg.errors import InputFileError, MissingFileError
from bevfg.io import write_imu_csv, write_kitti_poses, write_times, write_wheel_csv
from bevfg.types import ImuLog, WheelLog

KITTI_P0 = "7.188560e+02 0.000000e+00 6.071928e+02 0.000000e+00 0.000000e+00 7.188560e+02 1.852157e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00"  # noqa: E501
KITTI_P1 = "7.188560e+02 0.000000e+00 6.071928e+02 -3.861448e+02 0.000000e+00 7.188560e+02 1.852157e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00"  # noqa: E501
KITTI_P2 = "7.188560e+02 0.000000e+00 6.071928e+02 4.538225e+01 0.000000e+00 7.188560e+02 1.852157e+02 -1.130887e-01 0.000000e+00 0.000000e+00 1.000000e+00 3.779761e-03"  # noqa: E501
KITTI_TR = "4.276802e-04 -9.999672e-01 -8.084491e-03 -1.198459e-02 -7.210626e-03 8.081198e-03 -9.999413e-01 -5.403984e-02 9.999738e-01 4.859485e-04 -7.206933e-03 -2.921968e-01"  # noqa: E501


def _write_png(path, h=6, w=10, channels=3, value=None):
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(abs(hash(path.name)) % 2**32)
    shape = (h, w, channels) if channels > 1 else (h, w)
    img = rng.integers(0, 255, size=shape, dtype=np.uint8) if value is None else np.full(shape, value, np.uint8)
    assert cv2.imwrite(str(path), img)
    return img


def _camera_poses_forward(n, step=1.0):
    """KITTI camera-0 poses of a camera driving straight along its z axis."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = step * np.arange(n)
    return T


def make_kitti(tmp_path, n=4, folders=("image_0", "image_2"), with_gt=True, with_times=True):
    """A KITTI odometry dataset root with sequence 07 in the published layout."""
    seq = tmp_path / "kitti" / "sequences" / "07"
    for folder in folders:
        for k in range(n):
            _write_png(seq / folder / f"{k:06d}.png", channels=1 if folder == "image_0" else 3)
    (seq / "calib.txt").write_text(f"P0: {KITTI_P0}\nP1: {KITTI_P1}\nP2: {KITTI_P2}\nP3: {KITTI_P2}\nTr: {KITTI_TR}\n")
    if with_times:
        write_times(seq / "times.txt", 0.1036 * np.arange(n))
    if with_gt:
        write_kitti_poses(tmp_path / "kitti" / "poses" / "07.txt", _camera_poses_forward(n))
    return seq


def test_kitti_odometry_layout(tmp_path):
    seq_dir = make_kitti(tmp_path)
    seq = open_sequence(seq_dir)
    assert seq.kind == "kitti" and seq.name == "07" and len(seq) == 4
    np.testing.assert_allclose(seq.stamps, 0.1036 * np.arange(4))
    # image_2 preferred; intrinsics from P2.
    assert seq.extras["image_dir"] == "image_2"
    np.testing.assert_allclose(seq.camera.K, [[718.856, 0, 607.1928], [0, 718.856, 185.2157], [0, 0, 1]])
    assert (seq.camera.width, seq.camera.height) == (10, 6)
    # camera 2 is ~6 cm left of camera 0 (body +y), 1.65 m above the ground: offset -K^-1 P2[:, 3].
    P2 = np.array(KITTI_P2.split(), dtype=float).reshape(3, 4)
    offset_cam0 = -np.linalg.solve(P2[:, :3], P2[:, 3])
    np.testing.assert_allclose(seq.camera.T_body_cam[:3, 3], g.R_BODY_CAM @ offset_cam0 + [0, 0, 1.65], atol=1e-12)
    assert seq.camera.T_body_cam[1, 3] == pytest.approx(0.06, abs=0.01)
    img = seq.image(0)
    assert img.shape == (6, 10, 3) and img.dtype == np.uint8
    # forward camera motion along z comes out as body motion along +x.
    np.testing.assert_allclose(seq.gt_poses[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(seq.gt_poses[:, :3, 3], np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)], atol=1e-12)
    np.testing.assert_allclose(g.se2_xyt(seq.gt_se2)[:, 0], np.arange(4.0), atol=1e-12)
    traj = seq.gt_trajectory()
    assert traj.is_se2 and len(traj) == 4
    np.testing.assert_array_equal(traj.frame_ids, np.arange(4))
    assert seq.gt_trajectory(se2=False).poses.shape == (4, 4, 4)


def test_kitti_image_0_uses_p0(tmp_path):
    seq_dir = make_kitti(tmp_path, folders=("image_0",))
    seq = open_sequence(seq_dir)
    assert seq.extras["image_dir"] == "image_0"
    np.testing.assert_allclose(seq.camera.T_body_cam, g.T_BODY_CAM_FORWARD, atol=1e-12)
    img = seq.image(1)
    assert img.shape == (6, 10, 3)
    assert np.array_equal(img[..., 0], img[..., 2])  # grayscale replicated


def test_kitti_per_sequence_intrinsics(tmp_path):
    seq_dir = make_kitti(tmp_path, folders=("image_0",))
    text = (seq_dir / "calib.txt").read_text().replace("7.188560e+02", "7.000000e+02")
    (seq_dir / "calib.txt").write_text(text)
    assert open_sequence(seq_dir).camera.K[0, 0] == 700.0


def test_kitti_turn_conversion(tmp_path):
    """A left turn of the camera (about -y_cam = body z up) is a positive yaw in ours."""
    seq_dir = make_kitti(tmp_path, n=3, folders=("image_0",), with_gt=False)
    yaw = np.array([0.0, 0.1, 0.25])
    R_cam = g.so3_exp(np.c_[np.zeros(3), -yaw, np.zeros(3)])  # rotation about camera -y (up)
    T_wc = g.se3(R_cam, np.c_[-np.array([0.0, 0.5, 1.0]), np.zeros(3), np.array([0, 2.0, 4.0])])
    write_kitti_poses(tmp_path / "kitti" / "poses" / "07.txt", T_wc)
    xyt = g.se2_xyt(open_sequence(seq_dir).gt_se2)
    np.testing.assert_allclose(xyt[:, 2], yaw, atol=1e-12)
    np.testing.assert_allclose(xyt[:, 0], [0, 2, 4], atol=1e-12)  # forward
    np.testing.assert_allclose(xyt[:, 1], [0, 0.5, 1.0], atol=1e-12)  # camera -x (left) = body +y


def test_kitti_without_gt_and_times(tmp_path):
    seq_dir = make_kitti(tmp_path, with_gt=False, with_times=False)
    with pytest.warns(UserWarning, match="no times.txt"):
        seq = open_sequence(seq_dir)
    assert seq.gt_poses is None and seq.gt_se2 is None and seq.gt_trajectory() is None
    np.testing.assert_allclose(seq.stamps, [0, 0.1, 0.2, 0.3])


def test_kitti_errors(tmp_path):
    seq_dir = make_kitti(tmp_path, folders=("image_0",))
    # GT count mismatch names the pose file.
    write_kitti_poses(tmp_path / "kitti" / "poses" / "07.txt", _camera_poses_forward(3))
    with pytest.raises(InputFileError, match=r"07\.txt.*3 poses for 4 images"):
        open_sequence(seq_dir)
    write_kitti_poses(tmp_path / "kitti" / "poses" / "07.txt", _camera_poses_forward(4))
    # times count mismatch
    write_times(seq_dir / "times.txt", [0.0, 0.1])
    with pytest.raises(InputFileError, match=r"times\.txt.*2 timestamps for 4 images"):
        open_sequence(seq_dir)
    write_times(seq_dir / "times.txt", 0.1 * np.arange(4))
    # malformed calib: names the file and the line
    (seq_dir / "calib.txt").write_text(f"P0: {KITTI_P0}\nP1: 1 2 3\n")
    with pytest.raises(InputFileError, match=r"calib\.txt:2"):
        open_sequence(seq_dir)
    # calib without the row the image folder needs
    (seq_dir / "calib.txt").write_text(f"P0: {KITTI_P0}\n")
    seq_img2 = make_kitti(tmp_path / "b", folders=("image_2",))
    (seq_img2 / "calib.txt").write_text(f"P0: {KITTI_P0}\n")
    with pytest.raises(InputFileError, match="no P2 row"):
        open_sequence(seq_img2)
    # missing calib
    (seq_dir / "calib.txt").unlink()
    with pytest.raises(InputFileError, match="not a recognised sequence directory"):
        open_sequence(seq_dir)
    with pytest.raises(MissingFileError, match="calib"):
        open_sequence(seq_dir, layout="kitti")
    with pytest.raises(MissingFileError):
        open_sequence(tmp_path / "nowhere")


def test_corrupt_image_raises_naming_file(tmp_path):
    seq_dir = make_kitti(tmp_path, folders=("image_0",))
    bad = seq_dir / "image_0" / "000002.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    seq = open_sequence(seq_dir)
    seq.image(1)
    with pytest.raises(InputFileError, match=r"000002\.png"):
        seq.image(2)
    bad.unlink()
    with pytest.raises(InputFileError, match=r"000002\.png.*missing"):
        seq.image(2)
    with pytest.raises(IndexError):
        seq.image(4)


def test_crop_resize_adjusts_intrinsics(tmp_path):
    seq_dir = make_kitti(tmp_path, folders=("image_0",))
    native = open_sequence(seq_dir)
    seq = open_sequence(seq_dir, crop=(2, 1, 8, 4), resize=(16, 8))
    assert (seq.camera.width, seq.camera.height) == (16, 8)
    assert seq.image(0).shape == (8, 16, 3)
    K0, K = native.camera.K, seq.camera.K
    assert K[0, 0] == pytest.approx(2 * K0[0, 0]) and K[1, 1] == pytest.approx(2 * K0[1, 1])
    assert K[0, 2] == pytest.approx((K0[0, 2] - 2 + 0.5) * 2 - 0.5)
    assert K[1, 2] == pytest.approx((K0[1, 2] - 1 + 0.5) * 2 - 0.5)
    # A crop alone keeps pixel values: the cropped image is the window of the native one.
    only_crop = open_sequence(seq_dir, crop=(2, 1, 8, 4))
    np.testing.assert_array_equal(only_crop.image(3), native.image(3)[1:5, 2:10])
    with pytest.raises(ValueError, match="exceeds"):
        open_sequence(seq_dir, crop=(5, 0, 8, 4))


# ----------------------------------------------------------------------- real snippet


def test_real_kitti06_snippet(kitti06_snippet):
    with pytest.warns(UserWarning, match="10 Hz"):
        seq = open_sequence(kitti06_snippet)
    assert seq.kind == "kitti" and len(seq) == 51
    np.testing.assert_allclose(seq.camera.K, [[707.0912, 0, 601.8873], [0, 707.0912, 183.1104], [0, 0, 1]])
    assert (seq.camera.width, seq.camera.height) == (1226, 370)
    assert seq.stamps[-1] == pytest.approx(5.0)
    se2 = seq.gt_se2
    assert se2.shape == (51, 3, 3)
    np.testing.assert_allclose(se2[0], np.eye(3), atol=1e-9)
    length = g.path_length(se2)[-1]
    assert 55.0 < length < 65.0, length
    xyt = g.se2_xyt(se2[-1])
    assert xyt[0] > 55 and abs(xyt[1]) < 3 and abs(xyt[2]) < 0.1  # straight ahead along +x
    img = seq.image(50)
    assert img.shape == (370, 1226, 3) and img.dtype == np.uint8 and img.std() > 5
    assert list_sequences(kitti06_snippet) == [kitti06_snippet]


# ---------------------------------------------------------------------------- simulator


def make_sim(tmp_path, n=5, extra_meta=None, depth=True):
    """Simulator output in the agreed layout: OUT/sequences/NN + OUT/poses/NN.txt."""
    out = tmp_path / "OUT"
    seq = out / "sequences" / "00"
    W, H = 12, 8
    K = np.array([[10.0, 0, 5.5], [0, 10.0, 3.5], [0, 0, 1]])
    pitch = 0.05
    T_body_cam = np.eye(4)
    T_body_cam[:3, :3] = g.so3_exp([0.0, pitch, 0.0]) @ g.R_BODY_CAM
    T_body_cam[:3, 3] = [0.3, 0.0, 1.4]
    for k in range(n):
        _write_png(seq / "image_2" / f"{k:06d}.png", h=H, w=W)
        if depth:
            (seq / "depth_2").mkdir(parents=True, exist_ok=True)
            d = np.full((H, W), 5000 + k, np.uint16)
            d[0, 0] = 0
            cv2.imwrite(str(seq / "depth_2" / f"{k:06d}.png"), d)
    P = " ".join(repr(float(v)) for v in np.c_[K, np.zeros(3)].reshape(-1))
    (seq / "calib.txt").write_text("".join(f"P{i}: {P}\n" for i in range(4)))
    write_times(seq / "times.txt", 0.1 * np.arange(n))
    t = np.linspace(0, 0.4, 9)
    write_wheel_csv(seq / "wheel.csv", WheelLog(t, np.full(9, 5.0), np.full(9, 0.1), np.full(9, 4.9), np.full(9, 5.1)))
    write_imu_csv(seq / "imu.csv", ImuLog(t, np.full(9, 0.1)))
    (seq / "gt_motion.csv").write_text("t,v,omega\n0,5,0.1\n")
    meta = {"T_body_cam": T_body_cam.tolist(), "camera": {"width": W, "height": H, "K": K.tolist()}, "seed": 3}
    meta.update(extra_meta or {})
    (seq / "meta.yaml").write_text(yaml.safe_dump(meta))
    # Body motion: forward 0.5 m per frame while turning left 0.05 rad per frame.
    T_wb = g.se2_to_se3(g.se2(np.cumsum(np.r_[0, np.full(n - 1, 0.5)]), np.zeros(n), 0.05 * np.arange(n)))
    T_wc = g.se3_inverse(T_body_cam) @ T_wb @ T_body_cam  # world = camera 0 frame
    write_kitti_poses(out / "poses" / "00.txt", T_wc)
    return out, seq, T_wb, T_body_cam


def test_sim_layout(tmp_path):
    out, seq_dir, T_wb, T_body_cam = make_sim(tmp_path, extra_meta={"future_key": {"a": 1}, "world": "w3"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a well-formed sim sequence opens silently
        seq = open_sequence(seq_dir)
    assert seq.kind == "sim" and len(seq) == 5
    np.testing.assert_allclose(seq.camera.T_body_cam, T_body_cam)
    assert (seq.camera.width, seq.camera.height) == (12, 8)
    np.testing.assert_allclose(seq.gt_poses, T_wb, atol=1e-9)
    assert seq.wheel is not None and len(seq.wheel) == 9 and seq.wheel.v_left[0] == 4.9
    assert seq.imu is not None and seq.imu.gyro_z[0] == 0.1
    d = seq.depth(2)
    assert d.dtype == np.float32 and d[1, 1] == pytest.approx(5.002) and np.isnan(d[0, 0])
    assert seq.extras["meta"]["seed"] == 3
    assert list_sequences(out) == [seq_dir]


def test_sim_bad_meta(tmp_path):
    _, seq_dir, _, _ = make_sim(tmp_path, depth=False)
    meta = yaml.safe_load((seq_dir / "meta.yaml").read_text())
    assert open_sequence(seq_dir).depth(0) is None
    meta["T_body_cam"] = [[1, 0, 0], [0, 1, 0]]
    (seq_dir / "meta.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(InputFileError, match=r"meta\.yaml.*T_body_cam"):
        open_sequence(seq_dir)
    del meta["T_body_cam"]
    (seq_dir / "meta.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(InputFileError, match="missing key 'T_body_cam'"):
        open_sequence(seq_dir)
    (seq_dir / "meta.yaml").write_text("camera: [unclosed\n")
    with pytest.raises(InputFileError, match="invalid YAML"):
        open_sequence(seq_dir)


# --------------------------------------------------------------------------------- OXTS


def _oxts_line(vf, wu, wz):
    vals = np.zeros(30)
    vals[:3] = [49.0, 8.4, 110.0]
    vals[8], vals[22], vals[19] = vf, wu, wz
    vals[25:] = [4, 10, 4, 4, 4]
    return " ".join(f"{v:.10g}" for v in vals) + "\n"


def test_oxts_packets(tmp_path):
    seq_dir = make_kitti(tmp_path, n=4, folders=("image_0",))
    data = seq_dir / "oxts" / "data"
    data.mkdir(parents=True)
    for k in range(4):
        (data / f"{k:010d}.txt").write_text(_oxts_line(8.0 + k, 0.02 * k, 0.021 * k))
    (seq_dir / "oxts" / "timestamps.txt").write_text(
        "".join(f"2011-09-26 13:02:25.{k:01d}00000000\n" for k in range(4))
    )
    seq = open_sequence(seq_dir)  # one packet per frame: packets take the frame clock
    np.testing.assert_allclose(seq.wheel.t, seq.stamps)
    np.testing.assert_allclose(seq.wheel.v, [8, 9, 10, 11])
    np.testing.assert_allclose(seq.wheel.omega, 0.02 * np.arange(4))
    np.testing.assert_allclose(seq.imu.gyro_z, 0.021 * np.arange(4))
    # unsynced: own clock, relative to the first packet.
    wheel, _ = read_oxts(seq_dir / "oxts")
    np.testing.assert_allclose(wheel.t, [0, 0.1, 0.2, 0.3], atol=1e-6)
    (data / "0000000002.txt").write_text("1 2 3\n")
    with pytest.raises(InputFileError, match=r"0000000002\.txt.*30 numbers"):
        read_oxts(seq_dir / "oxts")
