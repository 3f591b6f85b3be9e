"""ONNX pairs exported for a camera on first use: the key, reuse, and two exports racing."""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from bevfg.types import Camera
from network import onnx_cache
from network.config import load_camera, load_network_config
from network.model import BEVOdometryNet
from network.onnx_cache import cache_key, cache_root, cached_onnx_pair
from network.onnx_runner import OnnxOdometry
from tests.conftest import REPO, TINY_NET


def _other_camera(cam: Camera) -> Camera:
    """The same mount with a 10 % longer focal length and the principal point 3 px to the right."""
    K = np.array(cam.K, dtype=np.float64)
    K[0, 0] *= 1.1
    K[1, 1] *= 1.1
    K[0, 2] += 3.0
    return Camera(K, np.array(cam.T_body_cam), cam.width, cam.height)


@pytest.fixture(scope="module")
def tiny():
    """A random-weight tiny network, its camera and another camera of the same size."""
    cfg = load_network_config("cpu", TINY_NET)
    cam = load_camera("sim", cfg)
    torch.manual_seed(0)
    return BEVOdometryNet(cfg, cam).eval(), cam, _other_camera(cam)


def test_cache_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("BEVFG_CACHE", str(tmp_path / "c"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache_root() == tmp_path / "c"
    monkeypatch.delenv("BEVFG_CACHE")
    assert cache_root() == tmp_path / "x" / "bevfg"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert cache_root() == tmp_path / "h" / ".cache" / "bevfg"


def test_the_key_names_model_and_camera(tiny):
    net, cam, other = tiny
    key = cache_key(net, cam, "a")[0]
    noisy = Camera(np.array(cam.K) + 1e-12, np.array(cam.T_body_cam) - 1e-12, cam.width, cam.height)
    assert cache_key(net, noisy, "a")[0] == key  # float noise far below a pixel: the same pair
    assert cache_key(net, other, "a")[0] != key
    assert cache_key(net, cam, "b")[0] != key  # other weights
    lower = Camera(np.array(cam.K), np.array(cam.T_body_cam), cam.width, cam.height)
    lower.T_body_cam[2, 3] -= 0.1  # mounted 10 cm lower
    assert cache_key(net, lower, "a")[0] != key
    levelled = BEVOdometryNet(load_network_config("cpu", [*TINY_NET, "attitude=given"]), cam)
    assert cache_key(levelled, cam, "a")[0] != key  # the lifting settings are part of the key


def _tmp_dirs(root):
    return [p for p in (root / "onnx").iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def exported(tiny, tmp_path_factory):
    """The tiny network's pair for the other camera, exported into a fresh cache (stderr captured)."""
    import contextlib
    import io

    net, _, other = tiny
    root = tmp_path_factory.mktemp("cache")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        got = cached_onnx_pair(net, other, "m1", root=root)
    return root, got, err.getvalue()


def _copy_of(pair_dir):
    """An ``_export_into`` stand-in that copies an exported pair (the export itself is tested above)."""

    def fake(tmp, *args):
        for name in onnx_cache.PAIR_FILES:
            shutil.copy(pair_dir / name, tmp / name)

    return fake


def test_a_pair_is_exported_once_then_reused(tiny, exported, monkeypatch, capsys):
    net, cam, other = tiny
    root, first, err = exported
    assert first.exported and first.directory.parent == root / "onnx"
    assert str(first.directory) in err  # the location is printed
    baked = json.loads((first.directory / "network.json").read_text())["camera"]
    np.testing.assert_allclose(baked["K"], other.K)  # exported for the camera asked for
    np.testing.assert_allclose(net.camera.K, cam.K)  # and the model left as it was
    assert json.loads((first.directory / "key.json").read_text())["model"] == "m1"

    def no_export(*args, **kwargs):
        raise AssertionError("exported again")

    monkeypatch.setattr(onnx_cache, "export_onnx", no_export)
    again = cached_onnx_pair(net, other, "m1", root=root)
    assert again == (first.directory, False)
    assert capsys.readouterr().err == ""  # printed once per process
    assert not _tmp_dirs(root)
    assert OnnxOdometry.from_dir(again.directory).image_size == (cam.width, cam.height)


def test_a_damaged_pair_is_exported_again(tiny, exported, tmp_path, monkeypatch):
    net, _, other = tiny
    monkeypatch.setattr(onnx_cache, "_export_into", _copy_of(exported[1].directory))
    d = cached_onnx_pair(net, other, "m2", root=tmp_path, announce=False).directory
    (d / "matcher.onnx").unlink()
    again = cached_onnx_pair(net, other, "m2", root=tmp_path, announce=False)
    assert again.exported and again.directory == d and (d / "matcher.onnx").is_file()
    assert not _tmp_dirs(tmp_path)


def test_the_loser_of_a_race_uses_the_winners_pair(tiny, exported, tmp_path, monkeypatch):
    """Another process publishes the same pair while this one exports: this copy is dropped."""
    net, _, other = tiny
    copy_pair = _copy_of(exported[1].directory)

    def export_while_another_wins(tmp, *args):
        copy_pair(tmp)
        winner = tmp.parent / cache_key(net, other, "m3")[0]
        shutil.copytree(tmp, winner)
        (winner / "winner").write_text("")

    monkeypatch.setattr(onnx_cache, "_export_into", export_while_another_wins)
    got = cached_onnx_pair(net, other, "m3", root=tmp_path, announce=False)
    assert not got.exported and (got.directory / "winner").is_file()
    assert not _tmp_dirs(tmp_path)


# Each racer exports (a copy of the exported pair, after a pause so that both are exporting at
# once) and publishes through the real code; it prints the directory it got and whether it won.
_RACER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from network import onnx_cache
    from network.config import load_camera, load_network_config
    from network.model import BEVOdometryNet
    from tests.network.test_onnx_cache import _copy_of, _other_camera
    from tests.conftest import TINY_NET

    copy_pair = _copy_of(Path(sys.argv[2]))
    def slow_copy(tmp, *args):
        print("exporting", end=" ")
        time.sleep(1.0)
        copy_pair(tmp)
    onnx_cache._export_into = slow_copy
    cfg = load_network_config("cpu", TINY_NET)
    cam = load_camera("sim", cfg)
    net, other = BEVOdometryNet(cfg, cam), _other_camera(cam)
    gate = Path(sys.argv[3])
    (gate / sys.argv[4]).touch()
    while len(list(gate.iterdir())) < 2:  # start together
        time.sleep(0.01)
    got = onnx_cache.cached_onnx_pair(net, other, "race", root=sys.argv[1])
    print(got.directory, got.exported)
    """
)


@pytest.mark.slow
def test_two_processes_exporting_the_same_pair_leave_one_valid_pair(tiny, exported, tmp_path):
    net, _, other = tiny
    env = {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    (tmp_path / "gate").mkdir()
    cmd = [sys.executable, "-c", _RACER, str(tmp_path / "cache"), str(exported[1].directory), str(tmp_path / "gate")]
    procs = [
        subprocess.Popen([*cmd, name], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for name in "ab"
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1].decode()[-2000:] for o in outs]
    said = [o[0].decode().split() for o in outs]
    assert all(w[0] == "exporting" for w in said)  # both exported at once
    key = cache_key(net, other, "race")[0]
    assert {w[1] for w in said} == {str(tmp_path / "cache" / "onnx" / key)}
    assert sorted(w[2] for w in said) == ["False", "True"]  # one published, the other used it
    assert [p.name for p in (tmp_path / "cache" / "onnx").iterdir()] == [key]  # the loser's copy is gone
    ort_net = OnnxOdometry.from_dir(said[0][1])
    img = np.random.default_rng(0).random((1, 3, net.cfg.image_height, net.cfg.image_width), dtype=np.float32)
    with torch.no_grad():
        ref = copy.deepcopy(net)
        ref.set_camera(other)
        want = ref.encode(torch.from_numpy(img)).desc.numpy()
    np.testing.assert_allclose(ort_net.encode(img).desc, want, atol=1e-4, rtol=1e-4)
