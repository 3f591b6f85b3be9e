"""Simulator output: determinism, read-back, ground-truth consistency of poses, images and logs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from bevfg.attitude import body_rates
from bevfg.config import to_dict
from bevfg.geometry import camera_to_body, euler_zyx, ground_plane_frame, se3, se3_inverse, zyx_angles
from bevfg.io import read_imu_csv, read_kitti_calib, read_kitti_poses, read_times, read_wheel_csv
from bevfg.sim import GT_COLUMNS, SIM_VERSION, is_complete, load_sim_config, prepare, simulate

SMALL = ["frames=12", "depth=true", "camera.width=160", "camera.height=48", "world.moving_cars=30"]
SEED = 4242


@pytest.fixture(scope="module")
def small_cfg():
    return load_sim_config(None, SMALL)


@pytest.fixture(scope="module")
def seq(tmp_path_factory, small_cfg) -> Path:
    out = tmp_path_factory.mktemp("sim")
    return simulate(small_cfg, out, "07", SEED, progress=False)


def _read_depth(path: Path) -> np.ndarray:
    mm = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16
    return mm.astype(np.float64) / 1000.0


def _read_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout_and_readback(seq, small_cfg):
    root = seq.parent.parent
    n = small_cfg.frames
    assert sorted(p.name for p in (seq / "image_2").iterdir()) == [f"{k:06d}.png" for k in range(n)]
    assert len(list((seq / "depth_2").iterdir())) == n
    poses = read_kitti_poses(root / "poses" / "07.txt")
    assert poses.shape == (n, 4, 4)
    np.testing.assert_array_equal(poses[0], np.eye(4))
    calib = read_kitti_calib(seq / "calib.txt")
    meta = yaml.safe_load((seq / "meta.yaml").read_text())
    K = np.array(meta["camera"]["K"])
    for name in ("P0", "P1", "P2", "P3"):
        np.testing.assert_allclose(calib.P[name], np.hstack([K, np.zeros((3, 1))]))
    np.testing.assert_allclose(calib.Tr, np.eye(4))
    t = read_times(seq / "times.txt")
    np.testing.assert_allclose(t, np.arange(n) / 10.0)
    wheel = read_wheel_csv(seq / "wheel.csv")
    imu = read_imu_csv(seq / "imu.csv")
    assert len(wheel) == len(imu) == (n - 1) * 10 + 1
    np.testing.assert_allclose(np.diff(wheel.t), 0.01)
    # three gyro axes; x and y read the body rates of the ground-truth rotation (noise 0.002 rad/s,
    # bias 0.003 rad/s at 1 sigma, so well within 0.03 rad/s)
    assert imu.three_axis
    gt = np.genfromtxt(seq / "gt_motion.csv", delimiter=",", names=True)
    w = body_rates(gt["t"], euler_zyx(gt["roll"], gt["pitch"], gt["yaw"]))
    np.testing.assert_allclose(imu.rates()[:, :2], w[:, :2], atol=0.03)
    assert np.corrcoef(imu.gyro_y, w[:, 1])[0, 1] > 0.5  # the pitch vibration shows
    assert meta["seed"] == SEED and meta["version"] == SIM_VERSION
    assert meta["config"] == to_dict(small_cfg)
    assert (meta["camera"]["width"], meta["camera"]["height"]) == (160, 48)
    img = _read_rgb(seq / "image_2" / "000000.png")
    assert img.shape == (48, 160, 3)
    assert is_complete(root, "07", SEED, small_cfg)
    assert not is_complete(root, "07", SEED + 1, small_cfg)
    assert not (root / ".partial").exists()


def test_project_kitti_reader_reads_it(seq, small_cfg):
    from bevfg.data.kitti import open_kitti

    s = open_kitti(seq)
    assert s.kind == "sim" and len(s.image_paths) == small_cfg.frames
    assert s.camera.width == 160
    assert s.wheel is not None and s.imu is not None and s.depth_paths is not None
    # the reader levels the files' poses (world = first body pose) on the ground plane
    gt = np.loadtxt(seq / "gt_motion.csv", delimiter=",", skiprows=1)
    T_0b = se3(euler_zyx(gt[::10, 4], gt[::10, 5], gt[::10, 6]), gt[::10, 1:4])
    np.testing.assert_allclose(s.gt_poses, ground_plane_frame(T_0b) @ T_0b, atol=1e-9)


def test_levelled_poses_carry_the_bodys_attitude_over_the_ground():
    """Levelled as the reader levels the files' poses, a 30 s drive's pitch, roll and height are the
    simulator's own over its flat city ground (not relative to the first frame's jitter, 0.12 deg
    here): what the levelled lift's "true" attitude is. (A short drive keeps the first frame's
    tilt across its path: the fit's prior.)"""
    cfg = load_sim_config(None, [*SMALL, "frames=300"])
    sim = prepare(cfg, SEED)
    sim.renderer.close()
    T_true = sim.T_Wb[sim.frame_log_idx]
    T_0b = se3_inverse(T_true[0]) @ T_true  # as the files hold them
    T = ground_plane_frame(T_0b) @ T_0b
    for got in (T, T_0b):
        roll, pitch, _ = zyx_angles(got[:, :3, :3])
        roll_t, pitch_t, _ = zyx_angles(T_true[:, :3, :3])
        err = np.degrees(max(np.abs(pitch - pitch_t).max(), np.abs(roll - roll_t).max()))
        assert (err < 0.005) if got is T else (err > 0.05)
    np.testing.assert_allclose(T[:, 2, 3], T_true[:, 2, 3], atol=0.002)


def test_camera_poses_give_body_motion(seq):
    """camera_to_body(T_wc, T_body_cam) of poses/NN.txt is the body motion of gt_motion.csv."""
    meta = yaml.safe_load((seq / "meta.yaml").read_text())
    T_bc = np.array(meta["T_body_cam"])
    T_wc = read_kitti_poses(seq.parent.parent / "poses" / f"{seq.name}.txt")
    T_wb = camera_to_body(T_wc, T_bc)
    gt = np.loadtxt(seq / "gt_motion.csv", delimiter=",", skiprows=1)
    assert (seq / "gt_motion.csv").read_text().splitlines()[0] == ",".join(GT_COLUMNS)
    g = gt[::10]
    np.testing.assert_allclose(T_wb[:, :3, 3], g[:, 1:4], atol=1e-9)
    roll, pitch, yaw = zyx_angles(T_wb[:, :3, :3])
    np.testing.assert_allclose(roll, g[:, 4], atol=1e-9)
    np.testing.assert_allclose(pitch, g[:, 5], atol=1e-9)
    np.testing.assert_allclose(np.unwrap(yaw), g[:, 6], atol=1e-9)
    # the camera looks forward and down, 1.65 m above the body origin
    np.testing.assert_allclose(T_bc[:3, 3], [0, 0, 1.65])
    assert T_bc[0, 2] > 0.99 and T_bc[2, 2] < 0  # optical axis forward, pitched down
    # the vehicle moves forward along body x
    step = se3_inverse(T_wb[:-1]) @ T_wb[1:]
    assert np.all(step[:, 0, 3] >= -1e-6)


def test_deterministic_bytes(seq, small_cfg, tmp_path):
    """Same seed and config -> identical bytes, also with a different ray-casting thread count."""
    other = simulate(small_cfg, tmp_path, "07", SEED, nthreads=1, progress=False)
    a, b = _files(seq.parent.parent), _files(other.parent.parent)
    assert a.keys() == b.keys()
    diff = [k for k in a if a[k] != b[k]]
    assert not diff, f"files differ between runs: {diff[:5]}"


def test_different_seeds_differ(small_cfg, tmp_path):
    a = prepare(small_cfg, 1)
    b = prepare(small_cfg, 2)
    ia, _ = a.renderer.render(a.T_Wc[0], 0.0, np.random.default_rng(0))
    ib, _ = b.renderer.render(b.T_Wc[0], 0.0, np.random.default_rng(0))
    assert np.abs(ia.astype(int) - ib.astype(int)).mean() > 10


def _cam_points(depth: np.ndarray, K: np.ndarray, stride: int = 1):
    """Pixels (N, 2) with a depth and their camera points (N, 3) from a depth map (H, W) metres."""
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[v, u]
    ok = z > 0
    uv = np.stack([u[ok], v[ok]], -1).astype(np.float64)
    rays = np.linalg.solve(K, np.c_[uv, np.ones(len(uv))].T).T
    return uv, rays * z[ok, None]


def _project(K, P):
    p = P @ K.T
    return p[:, :2] / p[:, 2:]


def test_ground_point_reprojects_within_a_pixel(seq, small_cfg):
    """World ground points seen in frame i, moved with the written GT poses and K into frame j,
    land (within a pixel) where the renderer's own rays through that pixel hit the scene."""
    sim = prepare(small_cfg, SEED)
    K = read_kitti_calib(seq / "calib.txt").intrinsics("P2")
    T_wc = read_kitti_poses(seq.parent.parent / "poses" / f"{seq.name}.txt")
    checked = 0
    for i, j in ((0, 5), (3, 11), (6, 2)):
        depth_i = _read_depth(seq / "depth_2" / f"{i:06d}.png")
        uv_i, P_i = _cam_points(depth_i, K, stride=3)
        ground = uv_i[:, 1] > 0.7 * depth_i.shape[0]  # lower image rows: road surface
        P_j = (se3_inverse(T_wc[j]) @ T_wc[i] @ np.c_[P_i[ground], np.ones(ground.sum())].T).T[:, :3]
        uv_j = _project(K, P_j)
        inside = (uv_j[:, 0] > 1) & (uv_j[:, 0] < 158) & (uv_j[:, 1] > 1) & (uv_j[:, 1] < 46) & (P_j[:, 2] > 1)
        uv_j, P_j = uv_j[inside], P_j[inside]
        # cast the renderer's rays through the projected (sub-pixel) positions in frame j;
        # frame j's city pose is anchored on frame 0 only: T_Wc(j) = T_Wc(0) @ T_wc(j)
        T_Wc_j = sim.T_Wc[0] @ T_wc[j]
        hit = sim.renderer.cast(T_Wc_j, sim.renderer.pixel_rays(uv_j), t=j / 10.0)
        Q_j = sim.renderer.pixel_rays(uv_j) * hit["t"][:, None]
        # pixel error of the 3-D disagreement, lateral and along the ray
        err_px = np.linalg.norm(_project(K, Q_j) - uv_j, axis=1)
        depth_err = np.abs(Q_j[:, 2] - P_j[:, 2])
        dz_dv = Q_j[:, 2] ** 2 / (K[1, 1] * 1.65)  # ground depth change per image row
        vis = np.isfinite(hit["t"]) & (depth_err < 1.0)  # skip points occluded in frame j
        assert vis.mean() > 0.8, f"frames {i}->{j}: only {vis.mean():.0%} of the points visible"
        assert np.all(err_px[vis] < 1e-3)
        assert np.percentile(depth_err[vis] / dz_dv[vis], 95) < 1.0, f"frames {i}->{j}: off by more than a pixel"
        checked += vis.sum()
    assert checked > 100


def test_rendered_images_agree_with_gt_warp(seq):
    """Warping frame i into frame j with the rendered depth and GT poses matches the image
    better than the same warp shifted by 1.5 px (catches sign/offset errors in the PNGs)."""
    K = read_kitti_calib(seq / "calib.txt").intrinsics("P2")
    T_wc = read_kitti_poses(seq.parent.parent / "poses" / f"{seq.name}.txt")
    for i, j in ((4, 5), (8, 6)):
        img_i = _read_rgb(seq / "image_2" / f"{i:06d}.png").astype(np.float32).mean(-1)
        img_j = _read_rgb(seq / "image_2" / f"{j:06d}.png").astype(np.float32).mean(-1)
        uv_j, P_j = _cam_points(_read_depth(seq / "depth_2" / f"{j:06d}.png"), K)
        P_i = (se3_inverse(T_wc[i]) @ T_wc[j] @ np.c_[P_j, np.ones(len(P_j))].T).T[:, :3]
        uv_i = _project(K, P_i).astype(np.float32)
        target = img_j[uv_j[:, 1].astype(int), uv_j[:, 0].astype(int)]

        def err(du, dv, uv_i=uv_i, img_i=img_i, P_i=P_i, target=target):
            m = uv_i + np.float32([du, dv])
            s = cv2.remap(img_i, m[:, :1].reshape(1, -1), m[:, 1:].reshape(1, -1), cv2.INTER_LINEAR, borderValue=-1)
            ok = (s[0] >= 0) & (P_i[:, 2] > 1)
            return np.mean(np.abs(s[0][ok] - target[ok]))

        e0 = err(0, 0)
        for du, dv in ((1.5, 0), (-1.5, 0), (0, 1.5), (0, -1.5)):
            assert e0 < err(du, dv), f"frames {i}->{j}: the GT warp is worse than one shifted by ({du}, {dv}) px"


def _integrate(t, v, omega, yaw0=0.0):
    """Planar dead reckoning (trapezoid on v and omega): x, y, yaw at t."""
    dt = np.diff(t)
    om = 0.5 * (omega[1:] + omega[:-1])
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(om * dt)])
    vm = 0.5 * (v[1:] + v[:-1])
    ym = 0.5 * (yaw[1:] + yaw[:-1])
    x = np.concatenate([[0.0], np.cumsum(vm * np.cos(ym) * dt)])
    y = np.concatenate([[0.0], np.cumsum(vm * np.sin(ym) * dt)])
    return x, y, yaw


def _logs(overrides, seed=11):
    """(gt_motion rows, wheel, imu, drawn errors) of a 60 s drive, without rendering images."""
    from bevfg.sim.roads import make_roads
    from bevfg.sim.route import plan_route
    from bevfg.sim.sensors import simulate_sensors
    from bevfg.sim.sequence import _rng
    from bevfg.sim.terrain import Terrain
    from bevfg.sim.vehicle import body_poses, drive

    cfg = load_sim_config(None, ["frames=601", *overrides])
    roads = make_roads(cfg.world, _rng(seed, 1))
    route = plan_route(roads, cfg.vehicle, _rng(seed, 2), 60 * cfg.vehicle.max_mps + 200)
    m = drive(route, cfg.vehicle, _rng(seed, 3), 6001, 100.0)
    body = body_poses(m, Terrain.make(cfg.world, _rng(seed, 1, 1)), cfg.vehicle, _rng(seed, 4))
    wheel, imu, draw = simulate_sensors(m.t, m.v, m.omega, body.gyro_z, cfg.sensors, cfg.vehicle.track_m, _rng(seed, 9))
    return m, wheel, imu, draw, cfg


def test_noise_free_logs_integrate_to_the_path():
    quiet = [
        "sensors.wheel_scale_error=[0.0, 0.0]",
        "sensors.wheel_scale_asym=0.0",
        "sensors.wheel_noise_mps=0.0",
        "sensors.slip=false",
        "sensors.gyro_noise_rps=0.0",
        "sensors.gyro_bias_rps=0.0",
        "sensors.gyro_bias_rw=0.0",
        "vehicle.jitter=false",
    ]
    m, wheel, imu, _, _ = _logs(quiet)
    x, y, _ = _integrate(wheel.t, wheel.v, wheel.omega, m.yaw[0])
    dist = np.sum(m.v) * 0.01
    assert dist > 150, "the test drive should cover some distance"
    pos_err = np.hypot(x - (m.x - m.x[0]), y - (m.y - m.y[0]))
    assert pos_err.max() < 0.002 * dist
    _, _, yaw_g = _integrate(imu.t, wheel.v, imu.gyro_z, m.yaw[0])
    # trapezoid integration of 100 Hz samples of a signal the model integrates at 400 Hz
    assert np.abs(yaw_g - m.yaw).max() < 3e-3
    assert np.abs(wheel.v_left - (m.v - m.omega * 0.8)).max() < 1e-9


def test_noisy_logs_stay_within_their_configured_noise():
    m, wheel, imu, draw, cfg = _logs([])
    s = cfg.sensors
    T = wheel.t[-1]
    # distance: the scale error plus slips, no more
    d_true = np.sum(np.abs(m.v)) * 0.01
    d_wheel = np.sum(wheel.v) * 0.01
    slip_bound = sum(frac * dur * cfg.vehicle.max_mps / 2 for _, dur, _, frac in draw.slips)
    noise_bound = 4 * s.wheel_noise_mps * np.sqrt(len(m.t)) * 0.01
    assert abs(d_wheel - d_true * (1 + draw.wheel_scale)) < noise_bound + slip_bound
    assert abs(draw.wheel_scale) <= max(abs(v) for v in s.wheel_scale_error)
    # gyro yaw drift: initial bias (known), then random walk + white noise within 4 sigma
    _, _, yaw_g = _integrate(imu.t, wheel.v, imu.gyro_z - draw.gyro_bias0, m.yaw[0])
    sigma = np.sqrt(s.gyro_noise_rps**2 * 0.01 * T + s.gyro_bias_rw**2 * T**3 / 3)
    # the gyro measures the body z rate, which differs from dpsi/dt by the pitch/roll
    # vibration terms (a few 1e-3 rad over a minute): allow 0.01 rad for them
    assert np.abs(yaw_g[-1] - m.yaw[-1]) < 4 * sigma + 0.01
    # ...and the bias is really there: integrating without removing it drifts by ~bias0 * T
    _, _, yaw_b = _integrate(imu.t, wheel.v, imu.gyro_z, m.yaw[0])
    assert abs((yaw_b[-1] - yaw_g[-1]) - draw.gyro_bias0 * T) < 1e-6


def test_speed_profile_varies():
    """Stops, accelerations and turns: a constant-speed path would make a trivial predictor unbeatable."""
    m, *_ = _logs([], seed=5)
    steps = m.v[::10] * 0.1
    assert m.v.max() <= 15.0 + 1e-9 and m.v.min() >= 0.0
    assert np.std(steps) / max(np.mean(steps), 1e-6) > 0.15
    assert np.abs(m.omega).max() > 0.1  # at least one turn


def test_bad_config_is_rejected():
    from bevfg.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown key"):
        load_sim_config(None, ["camera.widht=100"])
    with pytest.raises(ConfigError):
        load_sim_config(None, ["frames=0"])
