"""The simulator's look: sun cast shadows, camera effects, grey output and the KITTI camera preset."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import open3d as o3d
import open3d.core as o3c
import pytest

import bevfg.sim.traffic as traffic
from bevfg.data import open_sequence
from bevfg.geometry import R_BODY_CAM
from bevfg.sim import load_preset, load_sim_config, make_camera, prepare, simulate
from bevfg.sim.config import EffectsConfig, RenderConfig
from bevfg.sim.effects import blur_flow, interpolate_pose, jpeg_roundtrip, make_effects, motion_blur
from bevfg.sim.render import Renderer
from bevfg.sim.sequence import shutter_pose
from bevfg.sim.shadows import sunlit
from bevfg.sim.terrain import Terrain

SMALL = ["frames=12", "camera.width=160", "camera.height=48", "world.moving_cars=30", "effects.enabled=true"]
SEED = 4000  # a sunny world (sun elevation 60 deg), shadows cover part of the frame


@pytest.fixture(scope="module")
def base():
    """One prepared world (its renderer has shadows and every effect)."""
    sim = prepare(load_sim_config(None, SMALL), SEED, nthreads=1)
    sim.renderer.close()
    return sim


def _render(sim, shadows=True, effects=True, grey=False, nthreads=1, f=6):
    """Frame f of the prepared world, through a renderer with these switches."""
    r0 = sim.renderer
    cfg = dataclasses.replace(r0.cfg, shadows=shadows)
    fx = r0.effects if effects else None
    r = Renderer(sim.world, sim.camera, cfg, r0.look, nthreads=nthreads, effects=fx, grey=grey)
    try:
        T_open = shutter_pose(sim, f, r.effects.shutter_s, 100.0) if r.effects.shutter_s > 0 else None
        return r.render(sim.T_Wc[f], f / 10, np.random.default_rng(f), T_open)[0], r
    finally:
        r.close()


# ------------------------------------------------------------------ shadows


def _roof_scene() -> o3d.t.geometry.RaycastingScene:
    """One horizontal 4 x 4 m square 3 m above the origin."""
    v = np.array([[-2, -2, 3], [2, -2, 3], [2, 2, 3], [-2, 2, 3]], np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3c.Tensor(v), o3c.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
    return scene


def test_a_point_under_a_roof_is_in_its_shadow(base):
    """Sun overhead: the ground points under a roof (x = 0) lose their sun term, the others (x = 2.9 and
    4.5, beyond its edge at x = 2, and 10) keep it; with the sun 45 deg high in the west (-x) the shadow
    moves 3 m east: x = 2.9 and 4.5 are in it, x = 0 (its ray passes x = -3 at the roof's height) is not."""
    world = dataclasses.replace(base.world, moving=dataclasses.replace(base.world.moving, axis=np.zeros(0)))
    scene = _roof_scene()
    x = np.array([0.0, 10.0, 2.9, 4.5], np.float32)
    y = np.zeros(4, np.float32)
    z = np.zeros(4, np.float32)
    n = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    hit = {"time": 0.0, "origin": np.zeros(3)}
    for sun, want in (([0.0, 0.0, 1.0], [0, 1, 1, 1]), ([-0.7071, 0.0, 0.7071], [1, 1, 0, 0])):
        lam = np.full(4, 0.8, np.float32)
        got = sunlit(scene, world, np.array(sun), lam, x, y, z, n, np.full(4, 10.0, np.float32), hit, 1)
        np.testing.assert_array_equal(got, 0.8 * np.array(want, np.float32), err_msg=f"sun {sun}")
        assert (lam == 0.8).all()  # not changed in place


def test_a_moving_car_casts_a_shadow():
    """A car along x at (10, 0), half width 0.9 m, body 0.32-1.0 m: sun from +y at 53 deg elevation.
    The ray from (10, -1.5, 0) meets the body's side at y = -0.9, z = 0.8; from (10, -3, 0) it passes
    above the cabin; from (10, 1.5, 0) it leaves away from the car; (20, -1.5, 0) is behind it."""
    one = np.ones(1)
    cars = traffic.MovingCars(np.ones(1, np.int64), 0 * one, 10 * one, 0 * one, 2 * one, 0.9 * one, np.full(1, 7), 1e3)
    p = np.array([[10, -1.5, 0], [10, -3, 0], [10, 1.5, 0], [20, -1.5, 0]], np.float32)
    blocked = np.zeros(4, bool)
    traffic.shadow_cars(cars, Terrain(), 0.0, np.zeros(3), p, np.array([0.0, 0.6, 0.8]), blocked)
    np.testing.assert_array_equal(blocked, [True, False, False, False])


def test_shadows_only_darken(base):
    """The same frame with and without shadows (no effects): never brighter, and a clear part darker."""
    off, _ = _render(base, shadows=False, effects=False)
    on, _ = _render(base, shadows=True, effects=False)
    diff = on.astype(int) - off.astype(int)
    assert diff.max() <= 0
    assert (diff < -10).mean() > 0.05, (diff < -10).mean()


# ------------------------------------------------------------------ camera effects


def test_effects_switches():
    """The master switch gives the plain look; one switch off gives that effect's plain value and leaves
    the others' draws as they were."""
    rc = RenderConfig()
    on = make_effects(EffectsConfig(enabled=True), rc, np.random.default_rng(1))
    off = make_effects(EffectsConfig(enabled=False), rc, np.random.default_rng(1))
    assert (off.exposure, off.gamma, off.wb_gain, off.shutter_s, off.jpeg_quality) == (1, 1, (1, 1, 1), 0, 0)
    assert (off.vignetting, off.noise) == (rc.vignetting, rc.sensor_noise)
    no_blur = make_effects(EffectsConfig(enabled=True, motion_blur=False), rc, np.random.default_rng(1))
    assert no_blur.shutter_s == 0 and no_blur.jpeg_quality == on.jpeg_quality and no_blur.gamma == on.gamma
    assert 0.001 <= on.shutter_s <= 0.008 and 75 <= on.jpeg_quality <= 95 and on.wb_gain[1] == 1.0


def test_blur_flow_of_known_motions():
    """Camera moved 0.1 m forward during the shutter: no flow at the principal point, a point 2 m deep
    100 px right of it was at u = 100 * 2 / 2.1 px from it (the camera was 0.1 m farther back).
    A pure 0.01 rad turn about the camera y axis: ~fx * 0.01 px everywhere near the centre."""
    K = np.array([[200.0, 0, 80], [0, 200.0, 24], [0, 0, 1]])
    uv = np.array([[80.0, 24.0], [180.0, 24.0]])
    dirs = np.c_[(uv - K[:2, 2]) / 200.0, np.ones(2)].astype(np.float32)
    T = np.eye(4)
    T[2, 3] = 0.1  # the current camera 0.1 m ahead of the opening's, in the opening's frame
    flow = blur_flow(np.array([2.0, 2.0], np.float32), dirs, K, T, 50.0)
    np.testing.assert_allclose(flow, [[0, 0], [100 * 2 / 2.1 - 100, 0]], atol=1e-3)
    Rt = np.eye(4)
    Rt[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.01, 0.0]))[0]
    flow = blur_flow(np.array([np.inf, 5.0], np.float32), dirs, K, Rt, 50.0)
    np.testing.assert_allclose(flow[0], [2.0, 0.0], atol=0.01)
    short = blur_flow(np.array([2.0, 2.0], np.float32), dirs, K, T, 1.0)  # streaks clipped to 1 px
    np.testing.assert_allclose(np.hypot(*short[1]), 1.0, rtol=1e-5)


def test_motion_blur_spreads_a_line_along_the_flow():
    """A bright column under a 4 px horizontal flow spreads over the 5 columns it streaks across
    (5 taps, 1/5 each); the image total is kept away from the borders."""
    img = np.zeros((8, 20, 3), np.float32)
    img[:, 10] = 1.0
    flow = np.tile(np.array([-4.0, 0.0], np.float32), (8 * 20, 1))  # it was 4 px left of here
    out = motion_blur(img, flow)
    np.testing.assert_allclose(out[3, :, 0], [0.2 if 10 <= u <= 14 else 0.0 for u in range(20)], atol=1e-6)
    assert motion_blur(img, flow * 0.05) is img  # under a quarter pixel: untouched


def test_jpeg_changes_the_image_deterministically():
    img = (np.random.default_rng(0).random((48, 64, 3)) * 255).astype(np.uint8)
    a, b = jpeg_roundtrip(img, 80), jpeg_roundtrip(img, 80)
    assert a.shape == img.shape and np.array_equal(a, b) and not np.array_equal(a, img)
    grey = jpeg_roundtrip(img[..., 0], 80)
    assert grey.shape == img.shape[:2]


def test_interpolated_pose_and_shutter_pose(base):
    T0, T1 = np.eye(4), np.eye(4)
    T1[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.0, 0.2]))[0]
    T1[:3, 3] = [2.0, 0, 0]
    half = interpolate_pose(T0, T1, 0.5)
    np.testing.assert_allclose(half[:3, :3], cv2.Rodrigues(np.array([0.0, 0.0, 0.1]))[0], atol=1e-12)
    np.testing.assert_allclose(half[:3, 3], [1.0, 0, 0])
    sim = base
    np.testing.assert_allclose(shutter_pose(sim, 5, 0.0, 100.0), sim.T_Wc[5], atol=1e-12)
    k = sim.frame_log_idx[5]  # 4 ms before: 0.4 of the way back to the previous 100 Hz sample
    t0, t1 = ((sim.T_Wb[j] @ sim.camera.T_body_cam)[:3, 3] for j in (k - 1, k))
    np.testing.assert_allclose(shutter_pose(sim, 5, 0.004, 100.0)[:3, 3], 0.4 * t0 + 0.6 * t1, atol=1e-9)


def test_effects_change_the_frame_and_are_deterministic(base):
    """Shadows + every effect: the same bytes twice (and with 2 cores), different from the plain frame."""
    a, _ = _render(base)
    b, _ = _render(base, nthreads=2)
    plain, _ = _render(base, effects=False)
    assert np.array_equal(a, b)
    assert np.abs(a.astype(int) - plain.astype(int)).mean() > 2


# ------------------------------------------------------------------ grey and the KITTI camera


def test_grey_camera_gives_a_grey_image(base, tmp_path):
    """camera.grey: one channel, close to the luminance of the colour frame; written as a one-channel
    PNG in image_2/ that the project's reader returns as three equal channels."""
    grey, _ = _render(base, effects=False, grey=True)
    rgb, _ = _render(base, effects=False, grey=False)
    assert grey.ndim == 2 and grey.dtype == np.uint8 and grey.shape == rgb.shape[:2]
    assert np.abs(grey.astype(int) - cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(int)).mean() < 6
    cfg = load_sim_config(None, [*SMALL, "frames=3", "camera.grey=true"])
    seq = simulate(cfg, tmp_path, "00", SEED, nthreads=1, progress=False)
    png = cv2.imread(str(seq / "image_2" / "000001.png"), cv2.IMREAD_UNCHANGED)
    assert png.ndim == 2
    img = open_sequence(seq).image(1)
    assert img.shape == (48, 160, 3) and (img == png[..., None]).all()


def test_kitti_preset_camera():
    """KITTI odometry's left grey camera (1226 x 370) scaled to 640 x 193 as a resize moves pixel centres:
    f * s, (c + 0.5) * s - 0.5 per axis; level, 1.65 m up, grey; explicit keys win over the preset."""
    cfg = load_sim_config(None, ["camera.preset=kitti_gray"])
    cam = make_camera(cfg)
    sx, sy = 640 / 1226, 193 / 370
    want = [[707.0912 * sx, 0, (601.8873 + 0.5) * sx - 0.5], [0, 707.0912 * sy, (183.1104 + 0.5) * sy - 0.5], [0, 0, 1]]
    np.testing.assert_allclose(cam.K, want, rtol=1e-12)
    assert (cam.width, cam.height, cfg.camera.grey) == (640, 193, True)
    np.testing.assert_allclose(cam.T_body_cam[:3, :3], R_BODY_CAM, atol=1e-12)
    np.testing.assert_allclose(cam.T_body_cam[:3, 3], [0, 0, 1.65])
    wide = load_sim_config(None, ["camera.preset=kitti_gray", "camera.width=1226", "camera.grey=false"])
    np.testing.assert_allclose(make_camera(wide).K[0], [707.0912, 0, 601.8873], rtol=1e-12)
    assert (wide.camera.height, wide.camera.grey) == (370, False)
    preset = load_preset("train_kitti")
    assert preset.sim.camera == cfg.camera and (preset.count, preset.seed0, preset.name0) == (12, 4000, 40)
    with pytest.raises(ValueError, match="camera preset"):
        load_sim_config(None, ["camera.preset=kitti_colour"])


def test_random_camera_draws_within_its_ranges():
    cfg = load_sim_config(None, ["camera.random=true"])
    cams = [make_camera(cfg, np.random.default_rng(s)) for s in range(5)]
    heights = [c.T_body_cam[2, 3] for c in cams]
    fx = [c.K[0, 0] for c in cams]
    assert all(1.3 <= h <= 1.9 for h in heights) and len(set(heights)) == 5 and len(set(fx)) == 5
    lo, hi = (320 / np.tan(np.radians(a) / 2) for a in (95.0, 65.0))
    assert all(lo <= f <= hi for f in fx)
    with pytest.raises(ValueError, match="random"):
        make_camera(cfg)
