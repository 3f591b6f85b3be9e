"""Frames of another camera at the same centre, warped into the model's camera (network.warp, FrameStore)."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.errors import BevfgError
from bevfg.geometry import T_BODY_CAM_FORWARD
from bevfg.types import Camera
from tests.conftest import project_body_point


def _pitched(deg: float, f: float, cx: float, cy: float, w: int = 320, h: int = 96, shift=(0.0, 0.0, 0.0)) -> Camera:
    """A forward camera 1.65 m up, pitched ``deg`` down, with focal ``f`` and principal point (cx, cy)."""
    a = np.deg2rad(deg)
    R_pitch = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])  # about camera x
    T = np.array(T_BODY_CAM_FORWARD, dtype=np.float64)
    T[:3, :3] = T[:3, :3] @ R_pitch.T
    T[:3, 3] += shift
    return Camera(np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]]), T, w, h)


def test_homography_maps_every_point_at_every_depth_between_cameras_at_one_centre():
    from network.warp import camera_homography

    src, dst = _pitched(0.0, 700.0, 610.0, 180.0, 1226, 370), _pitched(3.0, 184.0, 159.5, 47.5)
    assert np.degrees(np.arcsin(-dst.T_body_cam[2, 2])) == pytest.approx(3.0)  # the axis 3° below the horizon
    H = camera_homography(src, dst)
    rng = np.random.default_rng(1)
    for _ in range(50):  # body points from 2 m to 80 m ahead: no parallax for a shared centre
        p = np.array([rng.uniform(2, 80), rng.uniform(-10, 10), rng.uniform(-1.5, 3.0)])
        us, ud = project_body_point(src, p), project_body_point(dst, p)
        q = H @ np.array([*us, 1.0])
        np.testing.assert_allclose(q[:2] / q[2], ud, atol=1e-8)


def test_another_camera_centre_is_refused():
    from network.warp import camera_homography, warp_to_camera

    a, b = _pitched(0.0, 184.0, 159.5, 47.5), _pitched(0.0, 184.0, 159.5, 47.5, shift=(0.0, 0.3, 0.0))
    with pytest.raises(BevfgError, match=r"0\.300 m from the model camera"):
        camera_homography(a, b, where="seq/07")
    with pytest.raises(BevfgError, match="seq/07"):
        warp_to_camera(np.zeros((96, 320, 3), np.uint8), a, b, where="seq/07")
    camera_homography(a, _pitched(2.0, 150.0, 150.0, 40.0, shift=(0.02, 0.0, 0.0)))  # within 5 cm: warped


class _Seq:
    """A stand-in sequence: a camera, images, a root."""

    def __init__(self, camera, images, root):
        self.camera, self.images, self.root = camera, images, root

    def image(self, k):
        return self.images[k]


def test_frame_store_warps_a_rotated_camera_and_refuses_a_moved_one():
    from network.config import load_network_config
    from network.dataset import FrameStore

    net = load_network_config("cpu")
    model_cam = _pitched(3.0, 184.0, 159.5, 47.5)
    same, rotated = _pitched(3.0, 736.0, 639.5, 191.5, 1280, 384), _pitched(0.0, 700.0, 610.0, 180.0, 1226, 370)
    rng = np.random.default_rng(0)
    img = {"same": rng.integers(0, 255, (384, 1280, 3), dtype=np.uint8), "rot": np.zeros((370, 1226, 3), np.uint8)}
    img["rot"][150:, :] = 200  # bright below row 150 of the level camera
    store = FrameStore([_Seq(same, [img["same"]], "a"), _Seq(rotated, [img["rot"]], "b")], net, camera=model_cam)
    assert store.warped[0] is None and store.warped[1] is rotated
    edge = np.argmax(store.frame(1, 0)[:, 160, 0] > 100)  # where the bright band starts in the model's view
    # the edge (row 149.5) is 30.5 px above the level camera's axis; a camera pitched 3° down sees it
    # at cy + f tan(atan(-30.5 / 700) - 3°)
    want = 47.5 + 184.0 * np.tan(np.arctan((149.5 - 180.0) / 700.0) - np.deg2rad(3.0))
    assert abs(edge - want) <= 1.0
    moved = _pitched(0.0, 700.0, 610.0, 180.0, 1226, 370, shift=(0.5, 0.0, 0.0))
    with pytest.raises(BevfgError, match=r"c: its camera centre is 0\.500 m"):
        FrameStore([_Seq(model_cam, [], "a"), _Seq(moved, [], "c")], net)


@pytest.mark.slow
def test_a_warped_render_matches_the_render_of_the_other_camera(tmp_path):
    """One world rendered by a level 82° camera and by a 70° camera pitched 3° down: the first warped
    into the second is much closer to it than the unwarped frame (resampling and aliasing remain)."""
    from bevfg.data import open_sequence
    from bevfg.sim import load_sim_config, simulate
    from network.warp import warp_to_camera

    base = ["frames=3", "camera.width=160", "camera.height=48"]
    simulate(load_sim_config(None, [*base, "camera.pitch_deg=0"]), tmp_path / "a", "00", 4343, progress=False)
    sims = [*base, "camera.pitch_deg=3", "camera.hfov_deg=70"]
    simulate(load_sim_config(None, sims), tmp_path / "b", "00", 4343, progress=False)
    a, b = open_sequence(tmp_path / "a" / "sequences" / "00"), open_sequence(tmp_path / "b" / "sequences" / "00")
    np.testing.assert_allclose(a.gt_poses, b.gt_poses)  # one world, one path
    target = b.image(1).astype(np.float64)
    warped = warp_to_camera(a.image(1), a.camera, b.camera).astype(np.float64)
    wrong = _pitched(-3.0, b.camera.K[0, 0], 79.5, 23.5, 160, 48)  # pitched up instead of down
    off = warp_to_camera(a.image(1), a.camera, wrong).astype(np.float64)
    err, raw, bad = (np.abs(x - target).mean() for x in (warped, a.image(1).astype(np.float64), off))
    assert err < 0.5 * raw and err < 0.6 * bad, (err, raw, bad)
