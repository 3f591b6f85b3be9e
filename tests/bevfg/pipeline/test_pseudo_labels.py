"""Pseudo-labels: dead reckoning against closed forms and a simulated world's ground truth,
their weights, that they never read the ground truth, and the refusals."""

from __future__ import annotations

import types

import numpy as np
import pytest
import yaml

from bevfg.data import open_sequence
from bevfg.errors import BevfgError
from bevfg.geometry import se2_exp, se2_xyt
from bevfg.pipeline.pseudo_labels import (
    LabelConfig,
    LabelSource,
    check_labels_possible,
    resolve_source,
    sequence_labels,
    speed_labels,
    step_table,
)
from bevfg.types import Camera, ImuLog, WheelLog


def _log(t, v, w):
    return WheelLog(t, np.full_like(t, v), np.full_like(t, w))


def test_constant_speed_and_yaw_rate_give_the_exact_arcs():
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)  # 100 Hz log
    stamps = np.arange(0.0, 3.0 + 1e-9, 0.1)  # 10 Hz frames
    lab = speed_labels(stamps, _log(t, 5.0, 0.2), None)
    step = se2_exp(np.array([0.5, 0.0, 0.02]))  # v dt, 0, omega dt
    for k in range(len(stamps) - 1):
        np.testing.assert_allclose(np.linalg.inv(lab.poses[k]) @ lab.poses[k + 1], step, atol=1e-12)
    np.testing.assert_allclose(lab.step_weight, 1.0)


def test_the_gyro_gives_the_yaw_when_there_is_one():
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    imu = ImuLog(t, np.full_like(t, -0.3))
    lab = speed_labels(np.array([0.0, 0.5, 1.0]), _log(t, 2.0, 0.7), imu)  # the wheel's omega is not used
    np.testing.assert_allclose(step_table(lab)[:, 2], [-0.15, -0.15], atol=1e-12)


def test_gaps_standstills_and_long_intervals_lose_weight():
    t = np.concatenate([np.arange(0.0, 1.0, 0.01), np.arange(2.0, 4.0 + 1e-9, 0.01)])  # no samples in (1, 2)
    v = np.where(t < 3.0, 4.0, 0.0)  # stands from t = 3 s
    log = WheelLog(t, v, np.zeros_like(t))
    stamps = np.array([0.0, 0.1, 0.2, 1.5, 2.2, 2.3, 2.4, 2.6, 3.5, 3.6])
    lab = speed_labels(stamps, log, None, LabelConfig(standstill_weight=0.1))
    w = lab.step_weight
    assert w[0] == w[1] == 1.0
    assert w[2] == 0.0 and w[3] == 0.0  # across the gap
    assert w[4] == w[5] == 1.0
    assert w[6] == pytest.approx(0.5)  # 0.2 s, twice the median frame interval (0.1 s)
    assert w[8] == pytest.approx(0.1)  # standing
    # an uncovered step continues at the last covered step's motion
    np.testing.assert_allclose(step_table(lab)[2, :3], step_table(lab)[1, :3], atol=1e-12)


def test_a_speed_log_without_a_yaw_rate_is_refused():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(BevfgError, match="no yaw rate"):
        speed_labels(np.array([0.0, 0.5]), WheelLog(t, np.ones_like(t), None), None, where="seq")


@pytest.fixture(scope="module")
def sim_seq(tiny_sim_root):
    return open_sequence(tiny_sim_root / "sequences" / "00")


def test_sim_labels_match_the_true_steps_within_the_sensor_noise(sim_seq, tiny_sim_root):
    """The simulator's wheel.csv (scale error <= 2 %, 0.05 m/s noise at 100 Hz) and imu.csv (bias
    drawn in meta.yaml, 0.002 rad/s noise) against its ground-truth steps, frame by frame."""
    meta = yaml.safe_load((tiny_sim_root / "sequences" / "00" / "meta.yaml").read_text())["sensor_noise"]
    lab = sequence_labels(sim_seq, LabelSource.SPEED)
    est = step_table(lab)
    g = sim_seq.gt_se2
    true = se2_xyt(np.linalg.inv(g[:-1]) @ g[1:])
    scale = abs(meta["drawn"]["wheel_scale"]) + abs(meta["drawn"]["wheel_asym"])
    # forward: the drawn scale error plus 4 sigma of 10 samples' noise (0.05 m/s / sqrt(10) * 0.1 s)
    bound_x = scale * np.abs(true[:, 0]) + 4 * 0.05 / np.sqrt(10) * 0.1 + 1e-3
    assert (np.abs(est[:, 0] - true[:, 0]) <= bound_x).all(), np.max(np.abs(est[:, 0] - true[:, 0]) - bound_x)
    # yaw: the bias (drawn, plus its random walk over the clip) times 0.1 s, plus 4 sigma of the noise
    bias = abs(meta["drawn"]["gyro_bias0"]) + 4 * meta["gyro_bias_rw"] * np.sqrt(sim_seq.stamps[-1])
    bound_yaw = bias * 0.1 + 4 * meta["gyro_noise_rps"] / np.sqrt(10) * 0.1
    assert np.max(np.abs(est[:, 2] - true[:, 2])) <= bound_yaw
    assert np.max(np.abs(est[:, 1] - true[:, 1])) < 0.01  # no side slip in the simulator
    assert (lab.step_weight > 0).all()


class _NoGroundTruth:
    """A sequence whose ground truth raises when anything reads it."""

    def __init__(self, seq):
        self._seq = seq

    def __getattr__(self, name):
        if name.startswith("gt") or name == "extras":
            raise AssertionError(f"the pseudo-labels read the ground truth ({name})")
        return getattr(self._seq, name)

    def __len__(self):
        return len(self._seq)


def test_speed_labels_never_read_the_ground_truth(sim_seq):
    plain = sequence_labels(sim_seq, LabelSource.SPEED)
    guarded = sequence_labels(_NoGroundTruth(sim_seq), LabelSource.AUTO)
    np.testing.assert_array_equal(plain.poses, guarded.poses)
    np.testing.assert_array_equal(plain.step_weight, guarded.step_weight)


def test_kitti_raw_speed_labels_never_read_the_gps_poses(shared_data):
    drive = shared_data / "kitti_raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"
    if not drive.is_dir():
        pytest.skip("no KITTI raw drive")
    seq = open_sequence(drive)
    lab = sequence_labels(_NoGroundTruth(seq), LabelSource.SPEED)
    # the OXTS speed and gyro agree with the GPS/INS poses: ~107 m, heading change ~ -8 deg
    g = seq.gt_se2
    path = np.linalg.norm(np.diff(g[:, :2, 2], axis=0), axis=1).sum()
    est = np.linalg.norm(np.diff(lab.poses[:, :2, 2], axis=0), axis=1).sum()
    assert est == pytest.approx(path, rel=0.02)
    assert np.degrees(se2_xyt(lab.poses[-1])[2]) == pytest.approx(np.degrees(se2_xyt(g[-1])[2]), abs=1.0)


def _fake_seq(wheel=None, imu=None, camera=None):
    cam = camera or Camera(np.array([[100.0, 0, 80], [0, 100.0, 24], [0, 0, 1]]), np.eye(4), 160, 48)
    return types.SimpleNamespace(root="/data/clip", name="clip", wheel=wheel, imu=imu, camera=cam)


def test_speed_labels_without_a_speed_log_are_refused_naming_the_sequence():
    with pytest.raises(BevfgError, match=r"/data/clip: has no speed log.*--labels geometric"):
        check_labels_possible(_fake_seq(), LabelSource.SPEED)
    t = np.arange(3.0)
    with pytest.raises(BevfgError, match=r"/data/clip: its speed log has no yaw rate"):
        check_labels_possible(_fake_seq(wheel=WheelLog(t, t, None)), LabelSource.SPEED)


def test_geometric_labels_need_a_camera_above_the_ground():
    with pytest.raises(BevfgError, match=r"/data/clip: the camera mount .* 0 m above the ground"):
        check_labels_possible(_fake_seq(), LabelSource.GEOMETRIC)


def test_auto_takes_speed_only_with_a_yaw_rate():
    t = np.arange(3.0)
    assert resolve_source(_fake_seq(), LabelSource.AUTO) is LabelSource.GEOMETRIC
    assert resolve_source(_fake_seq(wheel=WheelLog(t, t, None)), LabelSource.AUTO) is LabelSource.GEOMETRIC
    with_gyro = _fake_seq(wheel=WheelLog(t, t, None), imu=ImuLog(t, t))
    assert resolve_source(with_gyro, LabelSource.AUTO) is LabelSource.SPEED
