"""The network front end (bev-dwpvo) on a packaged model: backends, model-card settings."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from bevfg.config import to_dict
from bevfg.data import open_sequence
from bevfg.errors import InputFileError
from bevfg.frontends import make_frontend
from bevfg.geometry import nonholonomic_step
from network.calibrate import edge_shape_covariance, gap_factor
from network.checkpoint import CHECKPOINT_FORMAT, camera_to_dict
from network.config import load_network_config
from network.model import BEVOdometryNet
from network.package import package_model
from tests.conftest import TINY_NET


@pytest.fixture(scope="module")
def packaged(tiny_sim_root, tmp_path_factory):
    """A random-weight tiny model packaged for the tiny sequence's camera, with card settings."""
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", TINY_NET)
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, seq.camera.resized(cfg.image_width, cfg.image_height)).eval()
    tmp = tmp_path_factory.mktemp("model")
    state = {
        "format": CHECKPOINT_FORMAT,
        "network_config": to_dict(cfg),
        "camera": camera_to_dict(net.camera),
        "model": net.state_dict(),
        "train_config": {"data": {"pairs": {"max_m": 4.5}}},
    }
    torch.save(state, tmp / "x.ckpt")
    gaps = {"gaps": [1, 2, 3], "factors": [1.0, 2.0, 5.0]}
    out = package_model(tmp / "x.ckpt", tmp / "model", extra_card={"calibration": {"gap_factors": gaps}})
    return seq, out


def test_card_settings_reach_the_front_end(packaged):
    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    assert fe.max_baseline_m == 4.5
    assert fe.describe()["max_baseline_m"] == 4.5
    assert fe.gap_factors == json.loads((model / "model_card.json").read_text())["calibration"]["gap_factors"]


def test_gap_factors_scale_the_covariance(packaged):
    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    codes = [fe.encode(seq.image(k), k, seq.stamps[k]) for k in range(4)]
    base = fe.match(codes[0], codes[1]).cov
    fe.gap_factors = None
    plain = {g: fe.match(codes[0], codes[g]).cov for g in (1, 2, 3)}
    fe.gap_factors = {"gaps": [1, 2, 3], "factors": [1.0, 2.0, 5.0]}
    np.testing.assert_allclose(base, plain[1], rtol=1e-12)
    for g, f in ((2, 2.0), (3, 5.0)):
        np.testing.assert_allclose(fe.match(codes[0], codes[g]).cov, f * plain[g], rtol=1e-12)


def test_edge_shape_of_the_front_end_replaces_the_gap_factors(packaged, tmp_path):
    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    assert fe.edge_shape is None
    codes = [fe.encode(seq.image(k), k, seq.stamps[k]) for k in range(4)]
    fe.gap_factors = None
    plain = {g: fe.match(codes[0], codes[g]) for g in (1, 3)}
    shape = {"gaps": [1, 3], "scale": [[2.0, 0.5, 1.0], [1.0, 1.0, 3.0]], "corr": [[0.0, 0.0, 0.5], [0.1, 0.0, -0.2]]}
    card = json.loads((model / "model_card.json").read_text())
    card["calibration"]["edge_shape"] = {"bev-dwpvo": shape, "bev-dwpvo-ground": {"gaps": [1], "scale": [[9, 9, 9]]}}
    shutil.copytree(model, tmp_path / "m")
    (tmp_path / "m" / "model_card.json").write_text(json.dumps(card))
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=tmp_path / "m", backend="onnx")
    assert fe.edge_shape == shape and fe.gap_factors is not None  # its own entry; the gap factors unused
    for g, rel in plain.items():
        got = fe.match(codes[0], codes[g]).cov
        want = edge_shape_covariance(rel.cov, g, shape) if rel.ok else rel.cov
        np.testing.assert_allclose(got, want, rtol=1e-12)
    s1 = np.sqrt(np.diag(plain[1].cov))
    np.testing.assert_allclose(np.sqrt(np.diag(fe._calibrated(plain[1].cov, 1, True))), s1 * [2.0, 0.5, 1.0])
    np.testing.assert_allclose(fe._calibrated(plain[1].cov, 1, False), plain[1].cov)  # degenerate: as stated
    for bad, why in (({"gaps": [3, 1], "scale": [[1] * 3] * 2, "corr": [[0] * 3] * 2}, "increasing"),
                     ({"gaps": [3], "scale": [[1, 1]], "corr": [[0] * 3]}, "1 rows of 3"),
                     ({"gaps": [3], "scale": [[1, 0, 1]], "corr": [[0] * 3]}, "> 0"),
                     ({"gaps": [3], "scale": [[1] * 3], "corr": [[0.9, 0.9, -0.9]]}, "positive definite"),
                     ({"gaps": [3]}, "needs gaps, scale and corr")):  # fmt: skip
        card["calibration"]["edge_shape"] = {"bev-dwpvo": bad}
        (tmp_path / "m" / "model_card.json").write_text(json.dumps(card))
        with pytest.raises(InputFileError, match=rf"model_card.json.*edge_shape\['bev-dwpvo'\]: .*{why}"):
            make_frontend("bev-dwpvo", camera=seq.camera, model=tmp_path / "m", backend="onnx")


def test_gap_factor_interpolates_and_holds_at_the_ends():
    gaps, factors = [3, 6, 9], [1.5, 2.5, 4.0]
    assert gap_factor(gaps, factors, 3) == 1.5
    assert gap_factor(gaps, factors, 1) == 1.5
    assert gap_factor(gaps, factors, 7.5) == pytest.approx(3.25)
    assert gap_factor(gaps, factors, 30) == 4.0


def test_torch_and_onnx_backends_agree(packaged):
    seq, model = packaged
    fe_t = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    fe_o = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    a = [fe_t.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    b = [fe_o.encode(seq.image(k), k, seq.stamps[k]) for k in (0, 2)]
    ra, rb = fe_t.match(*a), fe_o.match(*b)
    np.testing.assert_allclose(ra.T_ij, rb.T_ij, atol=5e-4)
    assert ra.ok == rb.ok


def test_torch_only_model_dir_then_export_in_place(packaged, tmp_path):
    from bevfg.errors import BevfgError

    seq, model = packaged
    card = json.loads((model / "model_card.json").read_text())
    slim = tmp_path / "slim"
    package_model(model / "model.pt", slim, extra_card={"calibration": card["calibration"]}, onnx=False)
    assert not (slim / "encoder.onnx").exists() and set(
        json.loads((slim / "model_card.json").read_text())["files"]
    ) == {"model.pt"}
    make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="torch")
    with pytest.raises(BevfgError, match="bevfg export"):
        make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="onnx")
    package_model(slim / "model.pt", slim)  # what `bevfg export DIR/model.pt --out DIR` does
    package_model(slim / "model.pt", slim, onnx=False)  # packaging without ONNX removes a stale pair
    assert not (slim / "encoder.onnx").exists() and not (slim / "matcher.onnx").exists()
    package_model(slim / "model.pt", slim)
    again = json.loads((slim / "model_card.json").read_text())
    assert again["calibration"] == card["calibration"]
    assert {"encoder.onnx", "matcher.onnx"} <= set(again["files"])
    assert make_frontend("bev-dwpvo", camera=seq.camera, model=slim, backend="onnx").gap_factors


@pytest.fixture(scope="module")
def levelled(tiny_sim_root, tmp_path_factory):
    """A random-weight tiny model lifted at a given attitude (network ``attitude: given``), packaged."""
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    cfg = load_network_config("cpu", [*TINY_NET, "attitude=given"])
    torch.manual_seed(0)
    net = BEVOdometryNet(cfg, seq.camera.resized(cfg.image_width, cfg.image_height)).eval()
    tmp = tmp_path_factory.mktemp("levelled")
    state = {"format": CHECKPOINT_FORMAT, "network_config": to_dict(cfg), "camera": camera_to_dict(net.camera),
             "model": net.state_dict(), "train_config": {}}  # fmt: skip
    torch.save(state, tmp / "x.ckpt")
    return seq, package_model(tmp / "x.ckpt", tmp / "model")


def test_a_levelled_model_runs_on_both_backends_at_the_given_attitude(levelled):
    from bevfg.errors import BevfgError

    seq, model = levelled
    fe_t = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="torch")
    fe_o = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    assert fe_t.needs_attitude and fe_o.needs_attitude and fe_o.describe()["attitude"] == "given"
    att = {0: (0.01, -0.005), 2: (-0.008, 0.002)}
    a = [fe_t.encode(seq.image(k), k, seq.stamps[k], attitude=att[k]) for k in (0, 2)]
    b = [fe_o.encode(seq.image(k), k, seq.stamps[k], attitude=att[k]) for k in (0, 2)]
    np.testing.assert_allclose(b[0].data.desc, a[0].data.desc.numpy(), atol=2e-4, rtol=1e-3)
    ra, rb = fe_t.match(*a), fe_o.match(*b)
    np.testing.assert_allclose(ra.T_ij, rb.T_ij, atol=5e-4)
    level = fe_o.encode(seq.image(0), 0, seq.stamps[0], attitude=(0.0, 0.0))
    assert np.abs(level.data.desc - b[0].data.desc).max() > 1e-4  # the attitude reaches the lift
    for fe in (fe_t, fe_o):
        with pytest.raises(BevfgError, match="pitch and roll"):
            fe.encode(seq.image(0), 0, seq.stamps[0])


def test_an_image_only_model_refuses_an_attitude(packaged):
    from bevfg.errors import BevfgError

    seq, model = packaged
    fe = make_frontend("bev-dwpvo", camera=seq.camera, model=model, backend="onnx")
    assert not fe.needs_attitude
    with pytest.raises(BevfgError, match="images only"):
        fe.encode(seq.image(0), 0, seq.stamps[0], attitude=(0.0, 0.0))


def test_an_encoder_exported_without_the_attitude_input_is_refused(levelled, packaged, tmp_path):
    import shutil

    from bevfg.errors import BevfgError

    seq, model = levelled
    mixed = shutil.copytree(model, tmp_path / "mixed")
    shutil.copy(packaged[1] / "encoder.onnx", mixed / "encoder.onnx")  # an image-only graph beside model.pt
    with pytest.raises(BevfgError, match="re-export"):
        make_frontend("bev-dwpvo", camera=seq.camera, model=mixed, backend="onnx")


def test_ground_refined_front_end_takes_the_trackers_forward_motion(levelled, packaged):
    """bev-dwpvo-ground: the network's step, its x from the ground tracker seeded with it (within the gate),
    its yaw the network's or, by default, half way to the tracker's whole fit's, its lateral motion the
    network's or, by default, the one the x and yaw imply (no side slip)."""
    from bevfg.errors import BevfgError
    from bevfg.frontends import make_frontend
    from network.dataset import frame_attitude

    seq, model = levelled
    fe = make_frontend(
        "bev-dwpvo-ground", seq.camera, model=model, backend="onnx", gate_m=5.0, nonholonomic=False, ground_yaw_weight=0
    )
    plain = make_frontend("bev-dwpvo", seq.camera, model=model, backend="onnx")
    assert fe.name == "bev-dwpvo-ground" and fe.needs_attitude and fe.describe()["ground_refine_gate_m"] == 5.0
    att = frame_attitude(seq, [0, 3])
    codes = [fe.encode(seq.image(k), k, 0.1 * k, attitude=a) for k, a in zip((0, 3), att, strict=True)]
    net = plain.match(*[plain.encode(seq.image(k), k, 0.1 * k, attitude=a) for k, a in zip((0, 3), att, strict=True)])
    rel = fe.match(*codes)
    np.testing.assert_allclose(rel.cov, net.cov, atol=1e-9)  # the network's covariance
    np.testing.assert_allclose(rel.T_ij[:, :2], net.T_ij[:, :2], atol=1e-9)  # its rotation
    assert rel.T_ij[1, 2] == pytest.approx(net.T_ij[1, 2], abs=1e-9)  # and lateral motion
    assert rel.diagnostics["ground_yaw"] == 0.0 and fe.describe()["ground_yaw_y_half_m"] == 1.5  # the road corridor
    ground_codes = [type(c)(c.k, c.t, c.data[1]) for c in codes]
    ground = fe.refiner.tracker.match(*ground_codes, prior=net.T_ij)
    want_x = ground.T_ij[0, 2] if rel.diagnostics["ground_refined"] else net.T_ij[0, 2]
    assert rel.T_ij[0, 2] == pytest.approx(want_x, abs=1e-9)
    assert rel.diagnostics["ground_dx"] == pytest.approx(ground.T_ij[0, 2] - net.T_ij[0, 2], abs=1e-9)
    rolling = make_frontend("bev-dwpvo-ground", seq.camera, model=model, backend="onnx", gate_m=5.0, rear_axle_m=1.2)
    assert rolling.describe()["nonholonomic"] and rolling.refiner.tracker.fit_x_max == 10.0
    codes = [rolling.encode(seq.image(k), k, 0.1 * k, attitude=a) for k, a in zip((0, 3), att, strict=True)]
    truth = np.linalg.inv(seq.gt_se2[0]) @ seq.gt_se2[3]  # a good guess seeds the tracker (the weights are random)
    rel = rolling.match(*codes, prior=truth)
    got = rel.T_ij
    np.testing.assert_allclose(got, nonholonomic_step(got, 1.2), atol=1e-12)  # its lateral is the implied one
    tracker = rolling.refiner.tracker
    whole = tracker.fit_corridor(*ground_codes, tracker.correspondences(*ground_codes, prior=truth), y_half_m=1.5)
    assert rel.diagnostics["ground_yaw"] == 1.0 and whole.ok
    yaw = [np.arctan2(T[1, 0], T[0, 0]) for T in (got, net.T_ij, whole.T_ij)]
    assert yaw[0] == pytest.approx(0.5 * (yaw[1] + yaw[2]), abs=1e-9)  # half way to the tracker's
    with pytest.raises(BevfgError, match="levelled"):
        make_frontend("bev-dwpvo-ground", packaged[0].camera, model=packaged[1])
    with pytest.raises(BevfgError, match="gate_m"):
        make_frontend("bev-dwpvo-ground", seq.camera, model=model, gate_m=0.0)
    with pytest.raises(BevfgError, match="fit_x_max_m"):
        make_frontend("bev-dwpvo-ground", seq.camera, model=model, ground_fit_x_max_m=2.0)
    with pytest.raises(BevfgError, match="yaw_weight"):
        make_frontend("bev-dwpvo-ground", seq.camera, model=model, ground_yaw_weight=1.5)
    with pytest.raises(BevfgError, match="yaw_y_half_m"):
        make_frontend("bev-dwpvo-ground", seq.camera, model=model, ground_yaw_y_half_m=0.0)


def test_blend_yaw_moves_the_heading_by_its_weight_within_the_gate():
    from bevfg.frontends.ground_refined import blend_yaw
    from bevfg.geometry import se2, se2_xyt
    from bevfg.types import RelativePose

    T = se2(1.5, 0.1, 0.02)
    ground = RelativePose(0, 1, se2(1.6, 0.05, 0.06), np.eye(3), 1.0, True, {})
    got, used = blend_yaw(T, ground, 0.25, gate_m=0.5)
    assert used
    np.testing.assert_allclose(se2_xyt(got), [1.5, 0.1, 0.03], atol=1e-12)  # translation kept, yaw a quarter on
    np.testing.assert_allclose(blend_yaw(T, ground, 1.0, gate_m=0.5)[0][:2, :2], ground.T_ij[:2, :2], atol=1e-12)
    for g, gate, w in ((ground, 0.05, 0.5), (RelativePose(0, 1, ground.T_ij, np.eye(3), 1.0, False, {}), 0.5, 0.5),
                       (ground, 0.5, 0.0)):  # fmt: skip
        got, used = blend_yaw(T, g, w, gate_m=gate)
        assert not used
        np.testing.assert_array_equal(got, T)
    across = blend_yaw(se2(1.0, 0.0, np.pi - 0.01), RelativePose(0, 1, se2(1.0, 0.0, -np.pi + 0.03), np.eye(3), 1.0,
                       True, {}), 0.5, gate_m=0.5)[0]  # fmt: skip
    assert se2_xyt(across)[2] == pytest.approx(-np.pi + 0.01, abs=1e-9)  # along the shorter arc, through ±π
    far = blend_yaw(T, ground, 0.5, gate_m=0.5, reference=se2(4.0, 0.0, 0.0))  # gated against the reference
    assert not far[1]
    with pytest.raises(ValueError):
        blend_yaw(T, ground, 1.5, gate_m=0.5)


def test_refine_forward_keeps_the_network_step_outside_the_gate_or_on_failure():
    from bevfg.frontends.ground_refined import refine_forward
    from bevfg.geometry import se2
    from bevfg.types import RelativePose

    net = se2(1.5, 0.1, 0.02)
    near = RelativePose(0, 1, se2(1.6, 0.3, -0.05), np.eye(3), 1.0, True, {})
    T, refined = refine_forward(net, near, gate_m=0.5)
    assert refined and T[0, 2] == 1.6
    np.testing.assert_array_equal(T[:2, :2], net[:2, :2])
    assert T[1, 2] == 0.1
    for ground, gate in ((near, 0.1), (RelativePose(0, 1, near.T_ij, np.eye(3), 1.0, False, {}), 0.5)):
        T, refined = refine_forward(net, ground, gate_m=gate)
        assert not refined
        np.testing.assert_array_equal(T, net)


def test_refine_forward_gates_against_a_reference_when_given():
    from bevfg.frontends.ground_refined import refine_forward
    from bevfg.geometry import se2
    from bevfg.types import RelativePose

    net = se2(1.0, 0.0, 0.0)  # a skip edge the network got 3 m short
    ground = RelativePose(0, 1, se2(4.1, 0.05, 0.0), np.eye(3), 1.0, True, {})
    assert not refine_forward(net, ground, gate_m=0.8)[1]
    T, refined = refine_forward(net, ground, gate_m=0.8, reference=se2(4.0, 0.0, 0.0))
    assert refined and T[0, 2] == 4.1 and T[1, 2] == 0.0


def test_exported_card_inherits_the_stride_of_the_model_it_was_tuned_from(tmp_path, packaged):
    from network.package import inherited_stride

    src = tmp_path / "shipped"
    src.mkdir()
    (src / "model_card.json").write_text(json.dumps({"recommended_stride": 3}))
    assert inherited_stride({"train_config": {"init_from": str(src)}}) == 3
    assert inherited_stride({"train_config": {"init_from": str(src / "model.pt")}}) == 3
    assert inherited_stride({"train_config": {"init_from": str(tmp_path / "gone" / "x.ckpt")}}) == 1
    assert inherited_stride({"train_config": {}}) == 1 and inherited_stride({}) == 1
    _, model = packaged  # trained from scratch: stride 1 on its card, which the front end reads
    assert json.loads((model / "model_card.json").read_text())["recommended_stride"] == 1
    out = package_model(model / "model.pt", tmp_path / "m2", extra_card={"recommended_stride": 2}, onnx=False)
    seq, _ = packaged
    assert make_frontend("bev-dwpvo", camera=seq.camera, model=out, backend="torch").recommended_stride == 2


def test_the_ground_refined_front_end_takes_its_own_edge_shape(levelled, tmp_path):
    """calibration.edge_shape["bev-dwpvo-ground"] reaches bev-dwpvo-ground's edges, not bev-dwpvo's."""
    from network.dataset import frame_attitude

    seq, model = levelled
    shape = {"gaps": [3], "scale": [[1.5, 0.05, 0.3]], "corr": [[0.0, 0.0, 0.0]]}
    shutil.copytree(model, tmp_path / "m")
    card = json.loads((model / "model_card.json").read_text())
    card.setdefault("calibration", {})["edge_shape"] = {"bev-dwpvo-ground": shape}
    (tmp_path / "m" / "model_card.json").write_text(json.dumps(card))
    ground = make_frontend("bev-dwpvo-ground", seq.camera, model=tmp_path / "m", backend="onnx")
    plain = make_frontend("bev-dwpvo", seq.camera, model=tmp_path / "m", backend="onnx")
    assert ground.edge_shape == shape and plain.edge_shape is None
    att = frame_attitude(seq, [0, 3])
    net = plain.match(*[plain.encode(seq.image(k), k, 0.1 * k, attitude=a) for k, a in zip((0, 3), att, strict=True)])
    rel = ground.match(*[ground.encode(seq.image(k), k, 0.1 * k, attitude=a) for k, a in zip((0, 3), att, strict=True)])
    assert net.ok and rel.ok  # (a random-weight model still solves this pair)
    want = np.diag(np.diag(net.cov) * np.square([1.5, 0.05, 0.3]))
    np.testing.assert_allclose(rel.cov, want, rtol=1e-9, atol=1e-15)
