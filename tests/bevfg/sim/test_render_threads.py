"""The simulator's speed paths change no pixel: threaded shading, in-place value noise, the PNG writer thread."""

from __future__ import annotations

import numpy as np
import pytest

import bevfg.sim.sequence as sequence
from bevfg.sim import load_sim_config, prepare, simulate
from bevfg.sim.noise import _TABLE, NoiseBank

SMALL = ["frames=6", "depth=true", "camera.width=160", "camera.height=48", "world.moving_cars=30"]


def test_shading_thread_count_changes_no_pixel():
    """1, 2 and 3 shading threads give identical RGB and depth, also where fine octaves are resolved."""
    cfg = load_sim_config(None, SMALL)
    sim = prepare(cfg, 77, nthreads=1)
    r = sim.renderer
    for fx_scale in (1.0, 4.0):  # 4x: the footprints of a 640-pixel-wide image (more octaves live)
        r.fx = float(sim.camera.K[0, 0]) * fx_scale
        for f in (0, 5):
            frames = []
            for k in (1, 2, 3):
                r.nthreads = k
                frames.append(r.render(sim.T_Wc[f], f / 10, np.random.default_rng(f)))
            rgb1, depth1 = frames[0]
            assert (depth1 > 0).mean() > 0.3 and rgb1.std() > 5  # a real scene, not an empty frame
            for rgb, depth in frames[1:]:
                np.testing.assert_array_equal(rgb, rgb1)
                np.testing.assert_array_equal(depth, depth1)


def _value_reference(bank: NoiseBank, x, y, wavelength, channel):
    """The plain-expression value noise that NoiseBank.value computes in place."""
    c, s = bank._rot[channel % len(bank._rot)]
    ox, oy = bank._off[channel % len(bank._off)]
    f = np.float32(1.0 / wavelength)
    u = (c * x - s * y) * f + ox
    v = (s * x + c * y) * f + oy
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    fu = fu * fu * (3.0 - 2.0 * fu)
    fv = fv * fv * (3.0 - 2.0 * fv)
    m = _TABLE - 1
    idx = (iv.astype(np.int32) & m) * (_TABLE + 1) + (iu.astype(np.int32) & m)
    t = bank.table
    a, b, cc, d = t[idx], t[idx + 1], t[idx + _TABLE + 1], t[idx + _TABLE + 2]
    ab = a + (b - a) * fu
    cd = cc + (d - cc) * fu
    return ab + (cd - ab) * fv


def test_value_noise_matches_plain_expressions():
    bank = NoiseBank(3)
    rng = np.random.default_rng(0)
    x = rng.uniform(-3000, 3000, 5000).astype(np.float32)
    y = rng.uniform(-3000, 3000, 5000).astype(np.float32)
    for wl, ch in ((0.05, 3), (1.6, 17), (400.0, 60)):
        got = bank.value(x, y, wl, ch)
        assert got.dtype == np.float32 and 0.0 <= got.min() and got.max() < 1.0
        np.testing.assert_array_equal(got, _value_reference(bank, x, y, wl, ch))
    x0 = x.copy()
    bank.value(x, y, 1.0, 0)
    np.testing.assert_array_equal(x, x0)  # inputs are not modified


def test_failed_frame_write_is_raised(tmp_path, monkeypatch):
    """An error in the PNG writer thread stops the sequence, which then does not look complete."""
    calls = []
    real_png = sequence._png

    def flaky_png(img):
        calls.append(1)
        if len(calls) == 5:
            raise OSError("disk full (test)")
        return real_png(img)

    monkeypatch.setattr(sequence, "_png", flaky_png)
    cfg = load_sim_config(None, SMALL)
    with pytest.raises(OSError, match="disk full"):
        simulate(cfg, tmp_path, "00", 5, progress=False)
    assert not (tmp_path / "sequences" / "00").exists()
    assert not (tmp_path / "poses" / "00.txt").exists()
