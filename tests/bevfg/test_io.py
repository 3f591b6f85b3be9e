"""Round trips of every file format, real KITTI files, and clear errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg import geometry as g
from bevfg.errors import InputFileError, MissingFileError
from bevfg.io import (
    KittiCalib,
    atomic_write_text,
    read_kitti_calib,
    read_kitti_poses,
    read_times,
    read_trajectory,
    read_tum,
    write_kitti_calib,
    write_kitti_poses,
    write_times,
    write_tum,
)
from bevfg.types import Camera, Trajectory


def _random_se3(rng, n):
    return g.se3(g.so3_exp(rng.normal(scale=0.8, size=(n, 3))), rng.normal(scale=20, size=(n, 3)))


def test_kitti_poses_round_trip(tmp_path):
    poses = _random_se3(np.random.default_rng(1), 30)
    path = write_kitti_poses(tmp_path / "p.txt", poses)
    np.testing.assert_array_equal(read_kitti_poses(path), poses)  # exact: full precision


def test_kitti_poses_se2_lifted(tmp_path):
    T2 = g.se2(np.arange(4.0), -np.arange(4.0), np.linspace(-3, 3, 4))
    back = read_kitti_poses(write_kitti_poses(tmp_path / "p.txt", T2))
    np.testing.assert_allclose(g.se3_to_se2(back), T2, atol=1e-15)
    assert np.all(back[:, 2, 3] == 0)


def test_tum_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    traj = Trajectory(np.cumsum(rng.uniform(0.05, 0.2, 25)), _random_se3(rng, 25))
    back = read_tum(write_tum(tmp_path / "t.tum", traj))
    np.testing.assert_allclose(back.stamps, traj.stamps, rtol=0, atol=0)
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-12)


def test_tum_handles_rotation_near_pi(tmp_path):
    R = g.so3_exp(np.array([[np.pi, 0, 0], [0, np.pi - 1e-9, 0], [0, 0, -np.pi + 1e-9]]))
    traj = Trajectory(np.arange(3.0), g.se3(R, np.zeros((3, 3))))
    np.testing.assert_allclose(read_tum(write_tum(tmp_path / "t.tum", traj)).poses, traj.poses, atol=1e-9)


def test_times_round_trip(tmp_path):
    t = np.cumsum(np.full(10, 0.1036))
    np.testing.assert_array_equal(read_times(write_times(tmp_path / "times.txt", t)), t)


def test_calib_round_trip_labelled(tmp_path):
    P0 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    P1 = P0.copy()
    P1[0, 3] = -0.54 * 700
    Tr = np.eye(4)
    Tr[:3, 3] = [0.1, -0.2, 0.3]
    path = write_kitti_calib(tmp_path / "calib.txt", KittiCalib({"P0": P0, "P1": P1}, Tr))
    assert path.read_text().startswith("P0: ")
    c = read_kitti_calib(path)
    np.testing.assert_array_equal(c.P["P1"], P1)
    np.testing.assert_array_equal(c.Tr, Tr)
    assert c.baseline("P1") == pytest.approx(0.54)


def test_trajectory_autodetect(tmp_path):
    poses = _random_se3(np.random.default_rng(3), 5)
    write_kitti_poses(tmp_path / "k.txt", poses)
    write_times(tmp_path / "times.txt", np.arange(5) * 0.1)
    tr = read_trajectory(tmp_path / "k.txt", tmp_path / "times.txt")
    np.testing.assert_allclose(tr.stamps, np.arange(5) * 0.1)
    write_tum(tmp_path / "t.txt", tr)
    np.testing.assert_allclose(read_trajectory(tmp_path / "t.txt").poses, poses, atol=1e-12)
    write_times(tmp_path / "short.txt", np.arange(4) * 0.1)
    with pytest.raises(InputFileError, match="5 poses but 4 timestamps"):
        read_trajectory(tmp_path / "k.txt", tmp_path / "short.txt")


# ------------------------------------------------------------------ real KITTI files


def test_real_snippet_poses_and_calib(kitti06_snippet):
    poses = read_kitti_poses(kitti06_snippet / "poses.txt")
    assert poses.shape == (51, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    body = g.body_from_camera_trajectory(poses)
    assert g.path_length(body)[-1] == pytest.approx(60.0, rel=0.1)
    assert g.se2_xyt(body[-1])[0] > 50  # straight ahead: body x forward
    calib = read_kitti_calib(kitti06_snippet / "calib.txt")
    assert set(calib.P) == {"P0", "P1"}
    K = calib.intrinsics("P0")
    assert K[0, 0] == pytest.approx(707.0912) and K[0, 2] == pytest.approx(601.8873)
    assert calib.baseline("P1") == pytest.approx(0.537, abs=0.01)


def test_real_kitti00_ground_truth(shared_data):
    poses = read_kitti_poses(shared_data / "kitti_gt" / "00.txt")
    assert poses.shape == (4541, 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    assert g.path_length(poses)[-1] == pytest.approx(3724, rel=0.01)  # ~3.7 km
    t = read_times(shared_data / "kitti_gt" / "00_times.txt")
    assert len(t) == 4541 and t[0] == 0.0 and np.median(np.diff(t)) == pytest.approx(0.1036, abs=1e-3)


# ------------------------------------------------------------------ bad input


def _line(n):
    return " ".join(["1"] * n) + "\n"


def test_pose_line_with_11_numbers_names_file_and_line(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" + _line(11))
    with pytest.raises(InputFileError, match=r"poses\.txt:2: expected 12 numbers.*found 11"):
        read_kitti_poses(p)


def test_non_numeric_value_names_file_and_line(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n\n1 0 0 0 0 1 0 0 0 0 1 abc\n")
    with pytest.raises(InputFileError, match=r"poses\.txt:3: non-numeric value 'abc'"):
        read_kitti_poses(p)


def test_nan_and_bad_rotation_rejected(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 nan\n")
    with pytest.raises(InputFileError, match=r":1: non-finite"):
        read_kitti_poses(p)
    p.write_text("2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(InputFileError, match=r":1: rotation part is not a rotation"):
        read_kitti_poses(p)


def test_missing_file(tmp_path):
    with pytest.raises(MissingFileError, match=r"nope\.txt: KITTI pose file not found"):
        read_kitti_poses(tmp_path / "nope.txt")
    with pytest.raises(FileNotFoundError):
        read_kitti_calib(tmp_path / "calib.txt")


def test_tum_bad_input(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("# header\n0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n")
    with pytest.raises(InputFileError, match=r"t\.txt:3: timestamps are not strictly increasing"):
        read_tum(p)
    p.write_text("0 0 0 0 0 0 0 2\n")
    with pytest.raises(InputFileError, match=r":1: quaternion norm"):
        read_tum(p)
    p.write_text("0 0 0 0 0 0 1\n")
    with pytest.raises(InputFileError, match="expected 8 numbers"):
        read_tum(p)


def test_calib_bad_input(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("P0: 1 2 3\n")
    with pytest.raises(InputFileError, match=r"calib\.txt:1: expected 12 numbers"):
        read_kitti_calib(p)
    p.write_text("P0: " + _line(12) + _line(12))
    with pytest.raises(InputFileError, match=r":2: mixes labelled and unlabelled"):
        read_kitti_calib(p)
    p.write_text("P1: 700 0 600 0 0 700 180 0 0 0 1 0\n")
    with pytest.raises(InputFileError, match="no P0"):
        read_kitti_calib(p)


def test_empty_files_rejected(tmp_path):
    p = tmp_path / "times.txt"
    p.write_text("\n")
    with pytest.raises(InputFileError, match="no timestamps"):
        read_times(p)


def test_atomic_write_leaves_no_temp_files(tmp_path):
    atomic_write_text(tmp_path / "a" / "x.txt", "hello")
    assert (tmp_path / "a" / "x.txt").read_text() == "hello"
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["x.txt"]


def test_camera_resize_keeps_pixel_centres():
    K = np.array([[700.0, 0, 599.5], [0, 700, 179.5], [0, 0, 1]])
    cam = Camera(K, g.T_BODY_CAM_FORWARD, 1200, 360).resized(600, 180)
    assert cam.K[0, 0] == pytest.approx(350) and cam.K[0, 2] == pytest.approx(299.5)
    assert cam.K[1, 2] == pytest.approx(89.5)


def test_sensor_csv_round_trip(tmp_path):
    from bevfg.io import read_imu_csv, read_wheel_csv, write_imu_csv, write_wheel_csv
    from bevfg.types import ImuLog, WheelLog

    t = np.arange(50) * 0.01
    w = WheelLog(t, np.linspace(0, 5, 50), np.sin(t), np.linspace(0, 5, 50) - 0.1, np.linspace(0, 5, 50) + 0.1)
    back = read_wheel_csv(write_wheel_csv(tmp_path / "wheel.csv", w))
    for name in ("t", "v", "omega", "v_left", "v_right"):
        np.testing.assert_array_equal(getattr(back, name), getattr(w, name))
    no_lr = read_wheel_csv(write_wheel_csv(tmp_path / "w2.csv", WheelLog(t, w.v, w.omega)))
    assert np.all(np.isnan(no_lr.v_left))
    imu = ImuLog(t, np.cos(t))
    back = read_imu_csv(write_imu_csv(tmp_path / "imu.csv", imu))
    np.testing.assert_array_equal(back.gyro_z, imu.gyro_z)
    assert not back.three_axis and back.gyro_x is None
    imu3 = ImuLog(t, np.cos(t), 0.1 * np.sin(t), -0.2 * t)
    back = read_imu_csv(write_imu_csv(tmp_path / "imu3.csv", imu3))
    assert back.three_axis
    np.testing.assert_array_equal(back.rates(), np.c_[imu3.gyro_x, imu3.gyro_y, imu3.gyro_z])


def test_sensor_csv_bad_input(tmp_path):
    from bevfg.io import read_imu_csv, read_wheel_csv

    p = tmp_path / "wheel.csv"
    p.write_text("time,speed\n0,1\n")
    with pytest.raises(InputFileError, match=r"wheel\.csv:1: header lacks column\(s\) t, v \(needs t and v"):
        read_wheel_csv(p)
    p.write_text("t,v_left\n0,1\n")
    with pytest.raises(InputFileError, match=r":1: header has v_left but not v_right"):
        read_wheel_csv(p)
    p.write_text("t,gyro_z\n0,1\n0.01,x\n")
    with pytest.raises(InputFileError, match=r":3: non-numeric value 'x'"):
        read_imu_csv(p)
    p.write_text("t,gyro_z\n0,1\n0,2\n")
    with pytest.raises(InputFileError, match=r":3: timestamps are not strictly increasing"):
        read_imu_csv(p)
    p.write_text("t,gyro_z,gyro_x\n0,1,0\n")
    with pytest.raises(InputFileError, match=r":1: header has gyro_x but not gyro_y"):
        read_imu_csv(p)
    p.write_text("t,gyro_z,gyro_x,gyro_y\n0,1,0,0\n0.01,1,,0\n")
    with pytest.raises(InputFileError, match=r":3: non-finite gyro_x"):
        read_imu_csv(p)


def test_speed_only_and_lateral_speed_wheel_logs(tmp_path):
    from bevfg.io import read_wheel_csv, write_wheel_csv
    from bevfg.types import WheelLog

    p = tmp_path / "wheel.csv"
    p.write_text("t,v\n0,1.5\n0.01,1.25\n")
    log = read_wheel_csv(p)
    assert log.speed_only and log.omega is None and log.v_lat is None
    np.testing.assert_array_equal(log.v, [1.5, 1.25])
    p.write_text("t,v_left,v_right,accel\n0,1,2,9\n0.01,3,5,9\n")  # per-wheel speeds, no yaw rate
    log = read_wheel_csv(p)
    assert log.speed_only
    np.testing.assert_array_equal(log.v, [1.5, 4.0])
    np.testing.assert_array_equal(log.v_right, [2.0, 5.0])
    t = np.arange(5) * 0.1
    ins = WheelLog(t, np.full(5, 10.0), None, v_lat=np.linspace(-0.1, 0.1, 5))
    back = read_wheel_csv(write_wheel_csv(tmp_path / "ins.csv", ins))
    assert back.speed_only
    np.testing.assert_array_equal(back.v_lat, ins.v_lat)
    assert (tmp_path / "ins.csv").read_text().splitlines()[0] == "t,v_left,v_right,v,v_lat"


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,v\n0,1\n0.02,1\n0.01,1\n", r":4: timestamps are not strictly increasing"),
        ("t,v\n0,1\n0.01,1\n0.02,1\n", None),
        ("t,v\n0,1\n0.01,\n0.02,1\n", r":3: non-finite v"),
        ("t,v,omega\n0,1,0\n0.01,1,nan\n", r":3: non-finite omega"),
        ("t,v,v_lat\n0,1,0\n0.01,1,inf\n", r":3: non-finite v_lat"),
        ("t,v_left,v_right\n0,1,1\n0.01,1,\n", r":3: non-finite v_right"),
        ("t,v\n", r"no wheel odometry samples"),
    ],
)
def test_bad_wheel_logs_name_the_line(tmp_path, text, match):
    from bevfg.io import read_wheel_csv

    p = tmp_path / "wheel.csv"
    p.write_text(text)
    if match is None:
        assert len(read_wheel_csv(p)) == 3
        return
    with pytest.raises(InputFileError, match=match):
        read_wheel_csv(p)
