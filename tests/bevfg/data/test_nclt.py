"""NCLT reader against fixtures in NCLT's published layout and CSV formats."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bevfg import geometry as g
from bevfg.data import list_sequences, open_sequence
from bevfg.errors import InputFileError, MissingFileError
from tests.conftest import project_body_point

DATE = "2012-01-08"
T0 = 1326030975000000  # utime of the first frame (microseconds)
OMEGA = 0.1  # rad/s, positive about NCLT's z (down): a right turn
YAW0, X0, Y0 = 1.0, 100.0, -50.0
# NCLT's published Cam5 extrinsics (x, y, z, roll, pitch, yaw; degrees): the forward camera.
X_LB3_C5 = "0.041862,-0.001905,-0.000212,160.868615,89.9114152,160.619894"


def nclt_motion(t):
    """Forward 1 m/s while yawing right at OMEGA, in NCLT axes (x north, y east, z down)."""
    dx, dy = np.sin(OMEGA * t) / OMEGA, (1 - np.cos(OMEGA * t)) / OMEGA
    c, s = np.cos(YAW0), np.sin(YAW0)
    return np.c_[X0 + c * dx - s * dy, Y0 + s * dx + c * dy, np.full_like(t, -0.4), 0 * t, 0 * t, YAW0 + OMEGA * t]


def _rows(utime, values):
    return "".join(
        f"{int(u)}," + ",".join(f"{v:.12g}" for v in row) + "\n" for u, row in zip(utime, values, strict=True)
    )


def make_nclt(tmp_path, n=6, gt_gap_frame=None, odometry=True):
    """An NCLT root: images/DATE/lb3/Cam{1,5}, sensor_data/DATE, ground_truth, cam_params."""
    root = tmp_path / "nclt"
    frame_ut = T0 + 100000 * np.arange(n)  # 10 Hz
    rng = np.random.default_rng(0)
    for cam in ("Cam1", "Cam5"):
        d = root / "images" / DATE / "lb3" / cam
        d.mkdir(parents=True)
        for u in frame_ut:
            assert cv2.imwrite(str(d / f"{u}.tiff"), rng.integers(0, 255, (6, 8, 3), dtype=np.uint8))  # 8 wide, 6 high
    # Ground truth at 100 Hz, 3 ms after the frames' clock.
    gt_ut = T0 - 20000 + 3000 + 10000 * np.arange(10 * n + 4)
    if gt_gap_frame is not None:  # no GT sample within 60 ms of that frame
        gt_ut = gt_ut[np.abs(gt_ut - frame_ut[gt_gap_frame]) > 60000]
    (root / "ground_truth").mkdir(parents=True)
    gt = nclt_motion((gt_ut - T0) * 1e-6)
    text = _rows(gt_ut, gt)
    text = f"{gt_ut[0] - 10000}," + ",".join(["nan"] * 6) + "\n" + text  # NCLT files start with a NaN row
    (root / "ground_truth" / f"groundtruth_{DATE}.csv").write_text(text)
    sd = root / "sensor_data" / DATE
    sd.mkdir(parents=True)
    od_ut = T0 + 10000 * np.arange(10 * n)
    if odometry:
        (sd / "odometry_mu_100hz.csv").write_text(_rows(od_ut, nclt_motion((od_ut - T0) * 1e-6)))
        cov = np.zeros((len(od_ut), 21))
        iu = np.triu_indices(6)
        C = np.diag([0.04, 0.09, 1.0, 1.0, 1.0, 0.0025])
        C[0, 1] = C[1, 0] = 0.01  # x-y correlation
        C[0, 5] = C[5, 0] = 0.002  # x-yaw correlation
        cov[:] = C[iu]
        (sd / "odometry_cov_100hz.csv").write_text(_rows(od_ut, cov))
    (sd / "wheels.csv").write_text(_rows(od_ut[::3], np.tile([1.05, 0.95], (len(od_ut[::3]), 1))))
    ms = np.zeros((len(od_ut), 9))
    ms[:, 8] = OMEGA  # rot_h about z down
    (sd / "ms25.csv").write_text(_rows(od_ut, ms))
    cp = root / "cam_params"
    cp.mkdir()
    (cp / "K_cam5.csv").write_text("4.0,0,3.5\n0,5.0,2.5\n0,0,1\n")
    (cp / "x_lb3_c5.csv").write_text(X_LB3_C5 + "\n")
    return root, root / "images" / DATE, frame_ut


def test_nclt_layout_and_motion(tmp_path):
    root, seq_dir, frame_ut = make_nclt(tmp_path)
    seq = open_sequence(seq_dir)
    assert seq.kind == "nclt" and seq.name == DATE and len(seq) == 6
    np.testing.assert_allclose(seq.stamps, frame_ut * 1e-6)
    assert seq.gt_valid.all()
    # Right turn in NCLT (positive yaw about z down) = negative yaw in ours; y right -> left.
    t = (frame_ut - T0) * 1e-6 + 0.003  # nearest GT sample is 3 ms later
    xyt = g.se2_xyt(seq.gt_se2)
    xyt_gt0 = np.array([np.sin(OMEGA * 0.003) / OMEGA, -(1 - np.cos(OMEGA * 0.003)) / OMEGA, -OMEGA * 0.003])
    T_expect = g.se2_relative(
        g.se2(*xyt_gt0), g.se2(np.sin(OMEGA * t) / OMEGA, -(1 - np.cos(OMEGA * t)) / OMEGA, -OMEGA * t)
    )
    np.testing.assert_allclose(xyt, g.se2_xyt(T_expect), atol=1e-9)
    assert xyt[-1, 2] < 0 and xyt[-1, 1] < 0  # turned right
    np.testing.assert_allclose(seq.gt_poses[:, 2, 3], 0, atol=1e-9)  # constant height: level
    # Wheel odometry from odometry_mu: ~1 m/s forward, -OMEGA yaw rate.
    np.testing.assert_allclose(seq.wheel.v, 1.0, atol=1e-3)
    np.testing.assert_allclose(seq.wheel.omega, -OMEGA, atol=1e-9)
    np.testing.assert_allclose(seq.imu.gyro_z, -OMEGA)
    cov = seq.extras["odometry"]["cov"]
    assert cov.shape == (60, 6, 6)
    assert cov[0, 0, 1] == pytest.approx(-0.01) and cov[0, 1, 0] == pytest.approx(-0.01)  # y flips
    assert cov[0, 0, 5] == pytest.approx(-0.002)  # yaw flips
    assert cov[0, 1, 5] == pytest.approx(0.0) and cov[0, 5, 5] == pytest.approx(0.0025)
    np.testing.assert_allclose(seq.extras["wheels"]["v_left"], 1.05)
    assert list_sequences(root) == [seq_dir]


def test_nclt_camera_rotation(tmp_path):
    _, seq_dir, _ = make_nclt(tmp_path)
    seq = open_sequence(seq_dir)
    # Stored images are 8 wide x 6 high; rotated clockwise they are 6 wide x 8 high.
    assert (seq.camera.width, seq.camera.height) == (6, 8)
    img = seq.image(0)
    assert img.shape == (8, 6, 3)
    stored = cv2.cvtColor(cv2.imread(str(seq.image_path(0))), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(img, np.rot90(stored, k=-1))  # clockwise
    np.testing.assert_allclose(seq.camera.K, [[5.0, 0, 6 - 1 - 2.5], [0, 4.0, 3.5], [0, 0, 1]])
    # Cam5 after rotation is a level forward camera: optical z -> body x, x -> -y, y -> -z.
    R = seq.camera.T_body_cam[:3, :3]
    np.testing.assert_allclose(R, g.R_BODY_CAM, atol=0.02)
    assert seq.camera.T_body_cam[2, 3] == pytest.approx(1.23, abs=0.01)
    raw = open_sequence(seq_dir, rotate="none")
    assert (raw.camera.width, raw.camera.height) == (8, 6) and raw.image(0).shape == (6, 8, 3)
    high = open_sequence(seq_dir, body_height=0.3)
    assert high.camera.T_body_cam[2, 3] == pytest.approx(1.53, abs=0.01)


def test_nclt_projection_consistent_with_rotation(tmp_path):
    """A body-frame point projects onto the same image content with and without rotation."""
    _, seq_dir, _ = make_nclt(tmp_path)
    rot, raw = open_sequence(seq_dir), open_sequence(seq_dir, rotate="none")
    p_body = np.array([3.0, 0.2, 1.2, 1.0])

    u, v = project_body_point(raw.camera, p_body)
    u2, v2 = project_body_point(rot.camera, p_body)
    np.testing.assert_allclose([u2, v2], [raw.camera.height - 1 - v, u], atol=1e-9)


def test_nclt_gt_tolerance(tmp_path):
    _, seq_dir, _ = make_nclt(tmp_path, gt_gap_frame=2)
    seq = open_sequence(seq_dir, gt_tolerance=0.05)
    np.testing.assert_array_equal(seq.gt_valid, [True, True, False, True, True, True])
    assert np.isnan(seq.gt_poses[2]).all() and np.isnan(seq.gt_se2[2]).all()
    traj = seq.gt_trajectory()
    np.testing.assert_array_equal(traj.frame_ids, [0, 1, 3, 4, 5])
    assert any("no ground truth within 0.05 s" in n for n in seq.notes)
    loose = open_sequence(seq_dir, gt_tolerance=0.1)
    assert loose.gt_valid.all()


def test_nclt_wheels_fallback(tmp_path):
    _, seq_dir, _ = make_nclt(tmp_path, odometry=False)
    seq = open_sequence(seq_dir, wheel_track=0.5)
    np.testing.assert_allclose(seq.wheel.v, 1.0)
    np.testing.assert_allclose(seq.wheel.omega, (0.95 - 1.05) / 0.5)  # left faster: right turn, negative
    assert "odometry" not in seq.extras


def test_nclt_errors(tmp_path):
    root, seq_dir, _ = make_nclt(tmp_path)
    (root / "cam_params" / "x_lb3_c5.csv").write_text("1,2,3\n")
    with pytest.raises(InputFileError, match=r"x_lb3_c5\.csv:1.*6 values"):
        open_sequence(seq_dir)
    (root / "cam_params" / "x_lb3_c5.csv").unlink()
    with pytest.raises(MissingFileError, match=r"x_lb3_c5\.csv"):
        open_sequence(seq_dir)
    (root / "cam_params" / "x_lb3_c5.csv").write_text(X_LB3_C5 + "\n")
    gt = root / "ground_truth" / f"groundtruth_{DATE}.csv"
    lines = gt.read_text().splitlines()
    lines[3] = lines[3].replace(",", ",x", 1)
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"groundtruth_2012-01-08\.csv:4.*non-numeric"):
        open_sequence(seq_dir)
    lines[3] = lines[1]  # a repeated timestamp
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match="not strictly increasing"):
        open_sequence(seq_dir)
    with pytest.raises(MissingFileError, match="Cam2"):
        open_sequence(seq_dir, camera="Cam2")
    bad = next((seq_dir / "lb3" / "Cam5").iterdir())
    bad.rename(bad.with_name("frame.tiff"))
    with pytest.raises(InputFileError, match="utime"):
        open_sequence(seq_dir)
