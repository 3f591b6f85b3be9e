"""The simulator's speed paths change no pixel: albedo helper processes, the noise shortcuts,
in-place value noise, the row helpers, the PNG writer thread."""

from __future__ import annotations

import numpy as np
import pytest

import bevfg.sim.sequence as sequence
import bevfg.sim.workers as workers
from bevfg.sim import load_sim_config, prepare, simulate
from bevfg.sim.noise import _TABLE, NoiseBank, mod, smoothstep
from bevfg.sim.rows import blend_rows, put_rows

SMALL = ["frames=6", "depth=true", "camera.width=160", "camera.height=48", "world.moving_cars=30"]


@pytest.fixture
def shared_small_frames(monkeypatch):
    """Helper processes and several chunks per frame even for 160x48 frames."""
    monkeypatch.setattr(workers, "_MIN_SHARED_HITS", 0)
    monkeypatch.setattr(workers, "_MIN_CHUNK", 300)


def test_thread_count_changes_no_pixel(shared_small_frames):
    """1, 2 and 3 cores (0, 1 and 2 albedo helper processes) give identical RGB and depth,
    also where fine octaves are resolved."""
    cfg = load_sim_config(None, SMALL)
    sim = prepare(cfg, 77, nthreads=1)
    r = sim.renderer
    cases = [(fx_scale, f) for fx_scale in (1.0, 4.0) for f in (0, 5)]  # 4x fx: more octaves live
    frames = {}
    try:
        for k in (1, 2, 3):
            r.nthreads = k
            cpu0 = r.helper_cpu_s
            for fx_scale, f in cases:
                r.fx = float(sim.camera.K[0, 0]) * fx_scale
                frames[k, fx_scale, f] = r.render(sim.T_Wc[f], f / 10, np.random.default_rng(f))
            if k > 1:
                assert r._workers.helpers == k - 1 and r.helper_cpu_s > cpu0, k  # the helpers shaded
    finally:
        r.close()
    for fx_scale, f in cases:
        rgb1, depth1 = frames[1, fx_scale, f]
        assert (depth1 > 0).mean() > 0.3 and rgb1.std() > 5  # a real scene, not an empty frame
        for k in (2, 3):
            rgb, depth = frames[k, fx_scale, f]
            np.testing.assert_array_equal(rgb, rgb1, err_msg=f"{k} cores, fx x{fx_scale}, frame {f}")
            np.testing.assert_array_equal(depth, depth1, err_msg=f"{k} cores, fx x{fx_scale}, frame {f}")


def test_dead_helper_falls_back_to_one_thread(shared_small_frames):
    """A helper process that dies costs a warning, not the frame: the same pixels, shaded here."""
    sim = prepare(load_sim_config(None, SMALL), 77, nthreads=2)
    r = sim.renderer
    try:
        want = r.render(sim.T_Wc[3], 0.3, np.random.default_rng(3))
        assert r._workers is not None
        r._workers._procs[0].kill()
        r._workers._procs[0].join()
        with pytest.warns(UserWarning, match="helper"):
            got = r.render(sim.T_Wc[3], 0.3, np.random.default_rng(3))
        assert r._workers is None
        for a, b in zip(want, got, strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        r.close()


@pytest.mark.parametrize("m, takers", [(0, 2), (1, 2), (8191, 2), (123_000, 2), (123_000, 3), (50_000, 1)])
def test_chunk_bounds_cover_the_points_big_chunks_first(m, takers):
    b = np.array(workers.chunk_bounds(m, takers))
    assert b[0] == 0 and b[-1] == m, (m, takers)
    sizes = np.diff(b)
    assert (sizes > 0).all(), (m, takers)
    assert (sizes[:-1] >= workers._MIN_CHUNK).all(), (m, takers)
    assert (np.diff(sizes[:-1]) <= 0).all(), (m, takers)  # non-increasing before the remainder


def test_mod_matches_numpy():
    rng = np.random.default_rng(1)
    for period in (9.0, 12.0, 6.0, 1.2, 2, 0.075, 1.0):
        p32 = np.float32(period)
        grid = rng.integers(-40_000, 40_000, 20_000) * p32
        cases = [
            rng.uniform(-3000, 3000, 20_000),
            rng.standard_normal(20_000) * 1e-3,
            grid,  # exact multiples, and their neighbours on either side
            np.nextafter(grid.astype(np.float32), np.float32(np.inf)),
            np.nextafter(grid.astype(np.float32), np.float32(-np.inf)),
            [0.0, -0.0, 1e-40, -1e-40, 5e6, -5e6],
            [0.0, 1.5, np.inf, -np.inf, np.nan, 1e30],  # beyond the exact range: numpy's own result
        ]
        for a in cases:
            a = np.asarray(a, dtype=np.float32)
            with np.errstate(invalid="ignore"):
                want, got = np.mod(a, period), mod(a, period)
            assert got.dtype == np.float32, period
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32), err_msg=f"period {period}")
    x64 = rng.uniform(-10, 10, 100)
    np.testing.assert_array_equal(mod(x64, 1.2), np.mod(x64, 1.2))  # other dtypes: np.mod itself


def _fbm_reference(bank: NoiseBank, x, y, wavelength, octaves, fp, channel, gain=0.55, lacunarity=2.13):
    """fbm with every octave's footprint weight computed point by point (no batch shortcuts)."""
    out = np.zeros(len(x), dtype=np.float32)
    norm = sum(gain**k for k in range(octaves))
    amp, lam = 1.0, wavelength
    fp_safe = np.maximum(fp, np.float32(1e-4))
    for k in range(octaves):
        w = smoothstep(1.5, 3.5, np.float32(lam) / fp_safe)
        out += np.float32(amp) * w * (bank.value(x, y, lam, channel * 8 + k) - np.float32(0.5))
        amp *= gain
        lam /= lacunarity
    return out * np.float32(2.0 / norm)


@pytest.mark.parametrize(
    "fp_range", [(1e-3, 2e-3), (0.5, 3.0), (1e-3, 3.0), (0.0, 1e-5)], ids=["all-live", "fading", "mixed", "tiny"]
)
def test_fbm_equals_the_weighted_octave_sum(fp_range):
    bank = NoiseBank(5)
    rng = np.random.default_rng(2)
    x = rng.uniform(-500, 500, 4000).astype(np.float32)
    y = rng.uniform(-500, 500, 4000).astype(np.float32)
    fp = rng.uniform(*fp_range, 4000).astype(np.float32)
    for wl, octaves, ch in ((1.6, 3, 2), (0.12, 2, 3), (6.0, 4, 24)):
        got = bank.fbm(x, y, wl, octaves, fp, channel=ch)
        np.testing.assert_array_equal(got, _fbm_reference(bank, x, y, wl, octaves, fp, ch), err_msg=f"wl {wl}")


def test_row_helpers_match_numpy_indexing():
    rng = np.random.default_rng(3)
    dst = rng.random((500, 3), dtype=np.float32)
    idx = rng.choice(500, 120, replace=False)
    src = rng.random((120, 3), dtype=np.float32)
    want = dst.copy()
    want[idx] = src
    put_rows(dst, idx, src)
    np.testing.assert_array_equal(dst, want)
    w = rng.random(120, dtype=np.float32)
    for b in (src[::-1].copy(), np.array([0.9, 0.5, 0.1], np.float32), np.float32(0.9)):
        np.testing.assert_array_equal(blend_rows(src, w, b), src * (1 - w[:, None]) + w[:, None] * b)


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
