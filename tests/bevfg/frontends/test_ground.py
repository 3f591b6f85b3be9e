"""The ground plane seen by a camera: BEV grid, ground homography, ground-point variance."""

from __future__ import annotations

import numpy as np

from bevfg.frontends.ground import BevGrid, ground_homography, ground_point_variance, image_to_ground
from bevfg.geometry import transform_points


def test_grid_round_trip_and_orientation():
    g = BevGrid(res=0.1, x_min=2.0, x_max=12.0, y_min=-5.0, y_max=5.0)
    assert g.shape == (100, 100)
    xy = np.array([[2.05, 4.95], [11.95, -4.95], [7.0, 0.3]])
    px = g.to_px(xy)
    np.testing.assert_allclose(g.to_body(px), xy, atol=1e-12)
    # Far-left corner is the top-left pixel centre (0, 0); forward is up, left is left.
    np.testing.assert_allclose(g.to_px([[11.95, 4.95]]), [[0.0, 0.0]], atol=1e-9)
    A = g.A_body_px
    np.testing.assert_allclose((np.column_stack([px, np.ones(3)]) @ A.T)[:, :2], xy, atol=1e-12)


def test_ground_homography_matches_pinhole_projection(camera):
    H = ground_homography(camera)
    xy = np.array([[5.0, 0.0], [10.0, 2.0], [20.0, -3.0]])
    T_cam_body = np.linalg.inv(camera.T_body_cam)
    p_cam = transform_points(T_cam_body, np.column_stack([xy, np.zeros(3)]))
    pix = p_cam @ camera.K.T
    pix = pix[:, :2] / pix[:, 2:]
    h = np.column_stack([xy, np.ones(3)]) @ H.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], pix, atol=1e-9)
    back, ok = image_to_ground(H, pix)
    assert ok.all()
    np.testing.assert_allclose(back, xy, atol=1e-9)


def test_ground_point_variance_grows_with_range(camera):
    H = ground_homography(camera)
    var = ground_point_variance(H, [[5.0, 0.0], [10.0, 0.0], [20.0, 0.0]], sigma_px=1.0)
    # Along the viewing direction the footprint is x^2 / (f h): variance ~ x^4.
    f, h = camera.K[0, 0], 1.65
    expected_along = (np.array([5.0, 10.0, 20.0]) ** 2 / (f * h)) ** 2
    expected_across = (np.array([5.0, 10.0, 20.0]) / f) ** 2
    np.testing.assert_allclose(var, (expected_along + expected_across) / 2, rtol=1e-6)
