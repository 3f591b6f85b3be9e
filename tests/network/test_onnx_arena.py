"""The ONNX sessions share one CPU arena (bevfg run's peak memory), with the results of sessions of their own."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from network.onnx_runner import OnnxOdometry

MODEL = Path(__file__).resolve().parents[2] / "models" / "bevdwpvo-cpu-level"


@pytest.fixture(scope="module")
def runner():
    if not (MODEL / "encoder.onnx").is_file():
        pytest.skip("shipped levelled model not present")
    return OnnxOdometry.from_dir(MODEL, threads=1)


def test_sessions_use_the_shared_arena_and_give_the_bits_of_an_own_arena(runner):
    import onnxruntime as ort

    for session in (runner.encoder, runner.matcher):
        assert session.get_session_options().get_session_config_entry("session.use_env_allocators") == "1"
    own = ort.SessionOptions()
    own.intra_op_num_threads = 1  # the runner's encoder thread count (its deterministic default)
    plain = ort.InferenceSession(str(MODEL / "encoder.onnx"), own, providers=["CPUExecutionProvider"])
    w, h = runner.image_size
    rng = np.random.default_rng(0)
    for _ in range(2):  # the second call reuses the shared arena's freed blocks
        images = rng.random((1, 3, h, w), dtype=np.float32)
        attitude = np.array([[0.01, -0.005]], dtype=np.float32)
        ours = runner.encode(images, attitude)
        theirs = plain.run(list(ours._fields), {"images": images, "attitude": attitude})
        for a, b in zip(ours, theirs, strict=True):
            np.testing.assert_array_equal(a, b)


def test_encoded_maps_own_their_memory(runner):
    # A window of codes held between runs must not pin blocks of the arena the next run allocates from.
    w, h = runner.image_size
    images = np.random.default_rng(1).random((1, 3, h, w), dtype=np.float32)
    maps = runner.encode(images, np.zeros((1, 2), dtype=np.float32))
    for name, a in zip(maps._fields, maps, strict=True):
        assert a.flags.owndata and a.base is None, name
    raw = runner.encoder.run(list(maps._fields), {"images": images, "attitude": np.zeros((1, 2), np.float32)})
    assert not raw[2].flags.owndata  # onnxruntime's own outputs are views of its buffers (what the copy is for)
    for a, b in zip(maps, raw, strict=True):
        np.testing.assert_array_equal(a, b)


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


def test_release_memory_returns_the_encoders_activations_and_encoding_goes_on(runner):
    w, h = runner.image_size
    rng = np.random.default_rng(2)
    images = rng.random((1, 3, h, w), dtype=np.float32)
    attitude = np.array([[0.01, -0.005]], dtype=np.float32)
    before = runner.encode(images, attitude)
    for _ in range(2):
        runner.encode(rng.random((1, 3, h, w), dtype=np.float32), attitude)
    held = _rss_mib()
    runner.release_memory()
    # The shipped encoder's activations for one 640x96 frame are ~130 MiB resident.
    assert held - _rss_mib() > 60, (held, _rss_mib())
    for a, b in zip(before, runner.encode(images, attitude), strict=True):
        np.testing.assert_array_equal(a, b)
