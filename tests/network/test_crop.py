"""The ground crop (network ``crop_top``): images and camera cropped alike, everywhere they are made."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevfg.config import to_dict
from bevfg.data import open_sequence
from bevfg.frontends import make_frontend
from network.checkpoint import CHECKPOINT_FORMAT, camera_to_dict
from network.config import load_camera, load_network_config
from network.dataset import FrameStore, crop_rows, input_camera, preprocess
from network.frustum import ground_depth
from network.model import BEVOdometryNet
from network.package import package_model
from tests.conftest import TINY_NET, project_body_point

CROP_NET = [*TINY_NET, "image_height=32", "crop_top=0.5"]


def test_the_input_camera_sees_a_point_where_the_cropped_resized_image_shows_it():
    cam = load_camera("sim")  # 640x192
    cfg = load_network_config("cpu", ["image_width=320", "image_height=48", "crop_top=0.5"])
    net_cam = input_camera(cam, cfg)
    assert (net_cam.width, net_cam.height) == (320, 48)
    top = crop_rows(0.5, 192)
    assert top == 96
    for p in ([8.0, 1.5, 0.0], [15.0, -3.0, 0.2], [6.0, 0.0, 0.0]):
        u, v = project_body_point(cam, np.array(p))
        # the source pixel (u, v): row v - top of the crop, then halved about pixel centres
        expected = ((u + 0.5) * 0.5 - 0.5, (v - top + 0.5) * 0.5 - 0.5)
        np.testing.assert_allclose(project_body_point(net_cam, np.array(p)), expected, atol=1e-9)


def test_cropping_keeps_the_ground_depth_of_the_rows_kept():
    cam = load_camera("sim")
    full = load_network_config("cpu", ["image_width=640", "image_height=192"])
    crop = load_network_config("cpu", ["image_width=640", "image_height=96", "crop_top=0.5"])
    d_full = ground_depth(input_camera(cam, full), full)  # (48, 160)
    d_crop = ground_depth(input_camera(cam, crop), crop)  # (24, 160)
    assert d_crop.shape == (24, 160)
    np.testing.assert_allclose(d_crop, d_full[24:], rtol=1e-12)
    assert np.isfinite(d_crop).all()  # the bottom half of the simulator's image is all ground


def test_preprocess_cuts_the_top_rows_then_resizes():
    img = np.repeat(np.arange(192, dtype=np.uint8)[:, None, None], 640, axis=1).repeat(3, axis=2)
    out = preprocess(img, (640, 96), 0.5)
    assert out.shape == (96, 640, 3)
    assert out[0, 0, 0] == 96 and out[-1, 0, 0] == 191
    half = preprocess(img, (320, 48), 0.5)
    assert half.shape == (48, 320, 3) and abs(int(half[0, 0, 0]) - 96.5) <= 1
    np.testing.assert_array_equal(preprocess(img, (640, 192)), img)
    with pytest.raises(ValueError, match="fraction"):
        load_network_config("cpu", ["crop_top=0.95"])


def test_the_frame_store_crops_images_and_depth_maps(tiny_sim_depth_root):
    seq = open_sequence(tiny_sim_depth_root / "sequences" / "00")
    cfg = load_network_config("cpu", CROP_NET)
    store = FrameStore([seq], cfg)
    assert (store.camera.width, store.camera.height) == (128, 32)
    np.testing.assert_allclose(store.camera.K, input_camera(seq.camera, cfg).K)
    assert store.frame(0, 3).shape == (32, 128, 3)
    np.testing.assert_array_equal(store.frame(0, 3), preprocess(seq.image(3), (128, 32), 0.5))
    t = store.depth_targets(0, 3)
    assert t.shape == cfg.feature_size
    # the cropped rows are all ground: every cell has a target, and depth falls down the image
    assert (t >= 0).mean() > 0.9
    rows = [np.median(r[r >= 0]) for r in t]
    assert rows[0] > rows[-1]


@pytest.fixture(scope="module")
def cropped_model(tiny_sim_root, tmp_path_factory):
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", CROP_NET)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, input_camera(seq.camera, cfg)).eval()
    tmp = tmp_path_factory.mktemp("cropped")
    state = {"format": CHECKPOINT_FORMAT, "network_config": to_dict(cfg), "camera": camera_to_dict(net.camera),
             "model": net.state_dict(), "train_config": {}}  # fmt: skip
    torch.save(state, tmp / "x.ckpt")
    return seq, net, package_model(tmp / "x.ckpt", tmp / "model")


def test_a_cropped_model_runs_on_source_images_on_both_backends(cropped_model):
    seq, net, model = cropped_model
    fe_t = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    fe_o = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    a = [fe_t.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    b = [fe_o.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    np.testing.assert_allclose(b[0].data.desc, a[0].data.desc.numpy(), atol=2e-4, rtol=1e-3)
    np.testing.assert_allclose(fe_t.match(*a).T_ij, fe_o.match(*b).T_ij, atol=5e-4)
    # the front end feeds the network the crop, not the squashed whole image
    x = torch.from_numpy(preprocess(seq.image(0), (128, 32), 0.5)).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        direct = net.encode(x).desc
    np.testing.assert_allclose(a[0].data.desc.numpy(), direct.numpy(), atol=1e-5)
