"""KITTI raw drives: the devkit's OXTS poses and timestamps, the shared drive, malformed copies."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from bevfg.attitude import pitch_roll_from_gyro
from bevfg.cli import main
from bevfg.data import detect_layout, list_sequences, open_sequence
from bevfg.data.check import ImageCheck, check_path
from bevfg.data.oxts import (
    EARTH_RADIUS_M,
    OXTS_FIELDS,
    interpolate_poses,
    mercator,
    oxts_poses,
    read_devkit_stamps,
)
from bevfg.errors import InputFileError, MissingFileError
from bevfg.geometry import T_BODY_CAM_FORWARD, camera_to_body, path_length, se3, zyx_angles

DRIVE = "2011_09_26_drive_0001_sync"


@pytest.fixture(scope="module")
def raw_date(shared_data):
    d = shared_data / "kitti_raw" / "2011_09_26"
    if not (d / DRIVE).is_dir():
        pytest.skip(f"KITTI raw drive not found at {d / DRIVE}")
    return d


def _yaw(T):
    return float(np.arctan2(T[1, 0], T[0, 0]))


# ---------------------------------------------------------------- devkit conversions


def test_mercator_known_points():
    # Equator, scale 1: one degree of longitude is er * pi / 180; latitude 0 is y = 0.
    x, y = mercator(np.array([0.0]), np.array([1.0]), 1.0)
    assert x[0] == pytest.approx(EARTH_RADIUS_M * np.pi / 180.0)  # 111319.49 m
    assert y[0] == pytest.approx(0.0, abs=1e-6)
    # 45 deg north: y = er * ln(tan(67.5 deg)) = er * asinh(1) = 5621521.486 m.
    _, y45 = mercator(np.array([45.0]), np.array([0.0]), 1.0)
    assert y45[0] == pytest.approx(5621521.486, abs=1e-3)


def _packets(lat, lon, alt, roll, pitch, yaw):
    cols = {name: np.zeros(len(lat)) for name in OXTS_FIELDS}
    cols.update(lat=np.asarray(lat), lon=np.asarray(lon), alt=np.asarray(alt))
    cols.update(roll=np.asarray(roll), pitch=np.asarray(pitch), yaw=np.asarray(yaw))
    return cols


def test_oxts_poses_in_the_first_frame():
    # Heading north (yaw = +90 deg from east), moving 10 m east: the point is 10 m to the right.
    lat0 = 49.0
    dlon = 10.0 / (np.cos(np.deg2rad(lat0)) * EARTH_RADIUS_M * np.pi / 180.0)
    T = oxts_poses(_packets([lat0, lat0], [8.0, 8.0 + dlon], [100.0, 101.5], [0, 0], [0, 0], [np.pi / 2, np.pi / 2]))
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T[1, :3, 3], [0.0, -10.0, 1.5], atol=1e-6)
    # A 90 deg left turn in place (yaw east -> north) is +90 deg about the first frame's z.
    T = oxts_poses(_packets([lat0, lat0], [8.0, 8.0], [0, 0], [0, 0], [0, 0], [0.0, np.pi / 2]))
    assert _yaw(T[1]) == pytest.approx(np.pi / 2)


def test_interpolate_poses_constant_twist():
    # A pose moving on a circle: halfway in time is halfway along the arc (exact for a constant twist).
    T0, T1 = np.eye(4), se3(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [2.0, 2.0, 0.0])
    T, ok = interpolate_poses(np.array([0.0, 1.0]), np.stack([T0, T1]), np.array([0.5, 1.02, 1.2]), tolerance=0.05)
    assert ok.tolist() == [True, True, False]
    assert _yaw(T[0]) == pytest.approx(np.pi / 4)
    r = 2.0  # the arc from (0, 0) to (2, 2) turning 90 deg has radius 2
    np.testing.assert_allclose(T[0, :2, 3], [r * np.sin(np.pi / 4), r * (1 - np.cos(np.pi / 4))], atol=1e-9)
    assert np.isnan(T[2]).all()


def test_devkit_stamps(tmp_path):
    f = tmp_path / "timestamps.txt"
    f.write_text("2011-09-26 13:02:25.000000000\n2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.1\n\n")
    t = read_devkit_stamps(f, "stamps")
    np.testing.assert_allclose(t - t[0], [0.0, 0.964389445, 1.1], atol=1e-6)
    f.write_text("1970-01-01 00:00:01.5\n1970-01-01 00:00:01.25\n")
    with pytest.raises(InputFileError, match=r"timestamps.txt:2: stamps are not strictly increasing"):
        read_devkit_stamps(f, "stamps")


# --------------------------------------------------------------------- the shared drive


def test_shared_drive(raw_date):
    seq = open_sequence(raw_date / DRIVE)
    assert seq.kind == "kitti_raw" and seq.name == DRIVE and len(seq) == 108
    assert seq.stamps[0] == 0.0 and np.median(np.diff(seq.stamps)) == pytest.approx(0.1036, abs=2e-3)
    # Camera: calib_cam_to_cam.txt's P_rect_00 and S_rect_00; camera 0 mounted as in the odometry reader.
    cam = seq.camera
    np.testing.assert_allclose(cam.K, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    assert (cam.width, cam.height) == (1242, 375)
    np.testing.assert_allclose(cam.T_body_cam, T_BODY_CAM_FORWARD)
    assert seq.image(0).shape == (375, 1242, 3)
    # Ground truth: ~107 m, -8.3 deg, nearly flat, first pose the identity.
    gt = seq.gt_poses
    assert seq.gt_valid.all()
    np.testing.assert_allclose(gt[0], np.eye(4), atol=1e-12)
    assert path_length(gt)[-1] == pytest.approx(107.0, abs=1.0)
    assert np.rad2deg(_yaw(gt[-1])) == pytest.approx(-8.3, abs=0.1)
    assert abs(gt[-1, 2, 3]) < 1.0
    # The camera-0 poses are the body poses' camera form.
    np.testing.assert_allclose(camera_to_body(seq.extras["gt_camera_poses"], T_BODY_CAM_FORWARD), gt, atol=1e-6)


def test_shared_drive_position_against_velocities(raw_date):
    """Independent of the pose conversion: the Mercator path equals the integrated east/north velocities."""
    o = open_sequence(raw_date / DRIVE).extras["oxts"]
    x, y = mercator(o["lat"], o["lon"], np.cos(np.deg2rad(o["lat"][0])))
    dt = np.diff(o["t"])
    east = np.sum(0.5 * (o["ve"][1:] + o["ve"][:-1]) * dt)
    north = np.sum(0.5 * (o["vn"][1:] + o["vn"][:-1]) * dt)
    moved = np.hypot(x[-1] - x[0], y[-1] - y[0])
    assert np.hypot(east - (x[-1] - x[0]), north - (y[-1] - y[0])) < 0.01 * moved


def test_shared_drive_imu_and_speed(raw_date):
    seq = open_sequence(raw_date / DRIVE)
    imu, wheel = seq.imu, seq.wheel
    assert imu.three_axis and len(imu) == len(wheel) == 108
    np.testing.assert_array_equal(imu.t, seq.stamps)  # sampled at the frames
    # Body yaw rate integrated over the drive = the OXTS heading change (and the GT's), within 0.5 deg.
    turned = np.rad2deg(np.sum(0.5 * (imu.gyro_z[1:] + imu.gyro_z[:-1]) * np.diff(imu.t)))
    oxts_yaw = seq.extras["oxts"]["yaw"]
    assert turned == pytest.approx(np.rad2deg(oxts_yaw[-1] - oxts_yaw[0]), abs=0.5)
    assert turned == pytest.approx(np.rad2deg(_yaw(seq.gt_poses[-1])), abs=0.5)
    # x and y axes: the rates integrated into pitch and roll (y left: positive pitch nose down)
    # follow the ground truth's attitude (range ~0.9 and ~1.4 deg; with x, y negated the error is 0.9 / 1.8 deg).
    roll, pitch, _ = zyx_angles(seq.gt_poses)
    pr = pitch_roll_from_gyro(imu.t, imu.rates())
    assert np.rad2deg(np.abs(pr[:, 0] - pitch).max()) < 0.3 and np.rad2deg(np.abs(pr[:, 1] - roll).max()) < 0.3
    assert np.corrcoef(pr[:, 0], pitch)[0, 1] > 0.9 and np.corrcoef(pr[:, 1], roll)[0, 1] > 0.9
    # The OXTS-to-body rotation is a fraction of a degree: rates keep their axes.
    R_bi = T_BODY_CAM_FORWARD[:3, :3] @ seq.extras["calib"].T_rect0_imu[:3, :3]
    assert np.rad2deg(np.abs(np.array(zyx_angles(R_bi[None])))).max() < 1.0
    # Speed: ~9.7 m/s forward; the speed log's path length matches the ground truth's.
    assert wheel.v.mean() == pytest.approx(9.7, abs=0.2)
    assert np.abs(seq.extras["speed"]["v_lateral"]).max() < 0.5
    assert wheel.speed_only and np.array_equal(wheel.v_lat, seq.extras["speed"]["v_lateral"])
    dist = np.sum(0.5 * (wheel.v[1:] + wheel.v[:-1]) * np.diff(wheel.t))
    assert dist == pytest.approx(path_length(seq.gt_poses)[-1], rel=0.01)
    assert seq.extras["imu_accel"].shape == (108, 3)
    assert seq.extras["imu_accel"][:, 2].mean() == pytest.approx(9.81, abs=0.3)  # gravity, z up


def test_shared_drive_imu_body(raw_date):
    """body="imu": the OXTS axes are the body's, so the IMU log is the packets' rates at the frame times."""
    seq = open_sequence(raw_date / DRIVE, body="imu")
    o = seq.extras["oxts"]
    for axis in "xyz":
        np.testing.assert_allclose(
            getattr(seq.imu, f"gyro_{axis}"), np.interp(seq.stamps, o["t"], o[f"w{axis}"]), atol=1e-9
        )
    T = seq.camera.T_body_cam
    np.testing.assert_allclose(T[:3, :3], seq.extras["calib"].T_rect0_imu[:3, :3].T)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 1.65])
    level = open_sequence(raw_date / DRIVE)
    assert _yaw(seq.gt_poses[-1]) == pytest.approx(_yaw(level.gt_poses[-1]), abs=np.deg2rad(0.1))
    assert path_length(seq.gt_poses)[-1] == pytest.approx(path_length(level.gt_poses)[-1], abs=0.05)
    with pytest.raises(ValueError, match="unknown KITTI raw body frame 'gps'"):
        open_sequence(raw_date / DRIVE, body="gps")


def test_date_dir_opens_its_drive(raw_date, capsys):
    """`bevfg run` (open_sequence), `data check`/`data list` and `train` take the date directory."""
    assert detect_layout(raw_date / DRIVE) == "kitti_raw"
    assert list_sequences(raw_date) == [raw_date / DRIVE]
    assert open_sequence(raw_date).root == raw_date / DRIVE
    (rep,) = check_path(raw_date, ImageCheck.ENDS)
    assert rep.ok and rep.kind == "kitti_raw" and rep.frames == 108 and rep.imu["samples"] == 108
    assert main(["data", "list", str(raw_date)]) == 0
    assert "kitti_raw" in capsys.readouterr().out
    from network.dataset import open_training_sequences  # what `bevfg train` opens its data with

    (seq,) = open_training_sequences([raw_date], "train")
    assert seq.kind == "kitti_raw" and seq.gt_se2 is not None


def test_a_root_of_date_directories_opens_its_only_drive(raw_date, tmp_path):
    """A KITTI raw root (ROOT/DATE/DRIVE) with one drive opens it; with two it names both."""
    assert open_sequence(raw_date.parent).root == raw_date / DRIVE
    _copy_drive(raw_date, tmp_path / "raw" / "2011_09_26")
    _copy_drive(raw_date, tmp_path / "raw" / "2011_09_26", drive="2011_09_26_drive_0002_sync")
    with pytest.raises(InputFileError, match=r"holds 2 KITTI raw drives \(2011_09_26/2011_09_26_drive_0001_sync, "):
        open_sequence(tmp_path / "raw")
    with pytest.raises(InputFileError, match="not a recognised sequence directory"):
        open_sequence(tmp_path)  # two levels above the drives: not a KITTI raw root


# ---------------------------------------------------------------------- malformed copies


def _copy_drive(raw_date, dest, drive=DRIVE):
    """A writable copy: calibration and text files copied, the image folder symlinked."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in raw_date.glob("calib_*.txt"):
        shutil.copy(f, dest / f.name)
    src, dst = raw_date / DRIVE, dest / drive
    (dst / "image_00").mkdir(parents=True)
    (dst / "image_00" / "data").symlink_to(src / "image_00" / "data")
    shutil.copy(src / "image_00" / "timestamps.txt", dst / "image_00" / "timestamps.txt")
    shutil.copytree(src / "oxts", dst / "oxts")
    return dst


def _replace_line(path, lineno, text):
    lines = path.read_text().splitlines()
    lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


def test_missing_oxts_packet(raw_date, tmp_path):
    drive = _copy_drive(raw_date, tmp_path / "d")
    (drive / "oxts" / "data" / "0000000050.txt").unlink()
    with pytest.raises(MissingFileError, match=r"oxts/data/0000000050.txt: OXTS packet \(for line 51 of .*timestamps"):
        open_sequence(drive)


def test_short_oxts_packet(raw_date, tmp_path):
    drive = _copy_drive(raw_date, tmp_path / "d")
    f = drive / "oxts" / "data" / "0000000007.txt"
    f.write_text(" ".join(f.read_text().split()[:29]) + "\n")
    with pytest.raises(InputFileError, match=r"0000000007.txt:1: expected 30 numbers in an OXTS packet, found 29"):
        open_sequence(drive)


def test_dataformat_other_order(raw_date, tmp_path):
    drive = _copy_drive(raw_date, tmp_path / "d")
    f = drive / "oxts" / "dataformat.txt"
    lines = f.read_text().splitlines()
    lines[0], lines[1] = lines[1], lines[0]  # lon before lat
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"dataformat.txt:1: field 1 is 'lon', the reader expects 'lat'"):
        open_sequence(drive)


@pytest.mark.parametrize("folder", ["image_00", "oxts"])
def test_truncated_timestamp_line(raw_date, tmp_path, folder):
    drive = _copy_drive(raw_date, tmp_path / "d")
    f = drive / folder / "timestamps.txt"
    _replace_line(f, 17, "2011-09-26 13:02:2")
    with pytest.raises(
        InputFileError, match=rf"{folder}/timestamps.txt:17: cannot parse timestamp '2011-09-26 13:02:2'"
    ):
        open_sequence(drive)


def test_missing_and_malformed_calibration(raw_date, tmp_path):
    drive = _copy_drive(raw_date, tmp_path / "d")
    (tmp_path / "d" / "calib_imu_to_velo.txt").unlink()
    with pytest.raises(MissingFileError, match=r"d/calib_imu_to_velo.txt: KITTI raw calibration"):
        open_sequence(drive)
    drive = _copy_drive(raw_date, tmp_path / "e")
    f = tmp_path / "e" / "calib_cam_to_cam.txt"
    lineno = next(n for n, ln in enumerate(f.read_text().splitlines(), 1) if ln.startswith("P_rect_00:"))
    _replace_line(f, lineno, "P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02")
    with pytest.raises(
        InputFileError, match=rf"calib_cam_to_cam.txt:{lineno}: P_rect_00 needs 12 finite numbers, found 3"
    ):
        open_sequence(drive)


def test_several_drives_and_camera_choice(raw_date, tmp_path):
    date = tmp_path / "2011_09_26"
    first = _copy_drive(raw_date, date)
    second = _copy_drive(raw_date, date, "2011_09_26_drive_0002_sync")
    with pytest.raises(InputFileError, match=r"holds 2 KITTI raw drives \(2011_09_26_drive_0001_sync, .*0002_sync\)"):
        open_sequence(date)
    assert list_sequences(date) == [first, second]
    # A colour camera (its folder here holds camera 0's images, which have the same size).
    (first / "image_02").mkdir()
    (first / "image_02" / "data").symlink_to(raw_date / DRIVE / "image_00" / "data")
    shutil.copy(first / "image_00" / "timestamps.txt", first / "image_02" / "timestamps.txt")
    for seq in (
        open_sequence(first, camera="image_02"),
        open_sequence(first / "image_02"),
        open_sequence(first, camera=2),
    ):
        assert seq.extras["image_dir"] == "image_02" and seq.root == first
        assert seq.camera.K[0, 0] == pytest.approx(721.5377)
        # Camera 2 sits ~6 cm left of camera 0 (body y), at the same height.
        x, y, z = seq.camera.T_body_cam[:3, 3]
        assert 0.055 < y < 0.065 and abs(x) < 0.01 and z == pytest.approx(1.65, abs=0.01)
    with pytest.raises(ValueError, match="is camera image_02, but camera='image_00'"):
        open_sequence(first / "image_02", camera="image_00")
    with pytest.raises(MissingFileError, match=r"image_03/data: camera folder \(the drive has: image_00, image_02\)"):
        open_sequence(first, camera="image_03")
