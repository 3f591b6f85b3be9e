"""Hand-computed cases: perfect, scaled, yaw-biased and rigidly offset estimates."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from bevfg.eval import (
    KITTI_LENGTHS,
    Align,
    EvalError,
    ate,
    evaluate,
    format_table,
    log2_ratio,
    rte_rre,
    scale_by_first_m,
    scale_drift,
    scale_segments,
    short_lengths,
    umeyama,
)
from bevfg.geometry import se2, se3_exp, so3_exp
from bevfg.types import Trajectory

from .conftest import chain_se2, curvy_path, straight_line


def _scaled(traj: Trajectory, s: float) -> Trajectory:
    P = traj.poses.copy()
    d = P.shape[-1] - 1
    P[:, :d, d] *= s
    return Trajectory(traj.stamps, P)


def _expected_line_segments(n_frames: int, step: int, lengths) -> list[tuple[float, int]]:
    """(length, frames spanned) of every devkit segment on ``straight_line(n_frames)``: with
    integer distances, dist[l] > dist[f] + L first holds at l = f + L + 1."""
    out = []
    for L in lengths:
        for f in range(0, n_frames, step):
            if f + int(L) + 1 <= n_frames - 1:
                out.append((L, int(L) + 1))
    return out


def test_perfect_estimate_gives_zeros(curvy):
    r = evaluate(curvy, curvy)
    row = r.row()
    for key in ("rte_pct", "rre_deg_per_100m", "rte2d_pct", "rre2d_deg_per_100m", "ate_se3_rmse_m", "ate_sim3_mean_m"):
        assert row[key] == pytest.approx(0.0, abs=1e-9), key
    assert row["d_scale"] == pytest.approx(0.0, abs=1e-12)
    assert row["log2_se3_sim3"] == pytest.approx(0.0, abs=1e-6)  # both ATE ~1e-13 m
    assert r.lengths_source == "kitti" and r.lengths_m == KITTI_LENGTHS
    assert r.planar  # body poses, z up


@pytest.mark.parametrize("planar", [False, True])
def test_scaled_by_1_1_on_a_line_gives_exact_rte(line, planar):
    est = _scaled(line, 1.1)
    r = rte_rre(line, est, planar=planar)
    segs = _expected_line_segments(len(line), 10, KITTI_LENGTHS)
    # Relative motion of k frames: est moves 1.1 k, gt k -> |t_err| = 0.1 k, no rotation error.
    expected = np.mean([0.1 * k / L for L, k in segs]) * 100.0
    assert r.n_segments == len(segs)
    assert r.rte_pct == pytest.approx(expected, rel=1e-12)
    assert r.rte_pct == pytest.approx(10.0, abs=0.15)  # "RTE ~ 10 %"
    assert r.rre_deg_per_100m == pytest.approx(0.0, abs=1e-9)
    for p in r.per_length:
        assert p.rte_pct == pytest.approx(10.0 * (p.length_m + 1) / p.length_m, rel=1e-12)


def test_scaled_by_1_1_dscale_and_sim3(curvy):
    est = _scaled(curvy, 1.1)
    r = evaluate(curvy, est)
    assert r.scale_drift.d_scale == pytest.approx(np.log2(1.1), rel=1e-12)
    assert np.allclose(r.scale_drift.log2_ratio, np.log2(1.1))
    assert r.ate_sim3.rmse < 1e-9 and r.ate_sim2.rmse < 1e-9
    assert r.ate_sim3.alignment.s == pytest.approx(1 / 1.1, rel=1e-12)
    assert r.ate_se3.rmse > 1.0  # the rigid alignment cannot undo the scale
    assert r.log2_ate_se3_sim3 > 10  # finite although Sim(3) ATE is ~0
    assert 9.0 < r.rte < 10.5


@pytest.mark.parametrize("delta", [1e-4, -3e-4])
def test_constant_yaw_bias_gives_expected_rre(line, delta):
    # Every 1 m step of the estimate turns by delta: over k frames the heading error is k delta.
    est = Trajectory(line.stamps, chain_se2(se2(np.ones(len(line) - 1), 0.0, delta)))
    segs = _expected_line_segments(len(line), 10, KITTI_LENGTHS)
    expected = np.mean([abs(delta) * k / L for L, k in segs]) * 180 / np.pi * 100
    for planar in (False, True):
        r = rte_rre(line, est, planar=planar)
        assert r.rre_deg_per_100m == pytest.approx(expected, rel=1e-9), planar
    r = evaluate(line, est)
    assert r.rre == pytest.approx(expected, rel=1e-9)
    assert r.rte2d.rre_deg_per_100m == pytest.approx(expected, rel=1e-9)


def test_pure_se3_offset_vanishes_after_alignment(curvy):
    T_off = se3_exp(np.array([12.0, -7.0, 3.0, 0.1, -0.2, 0.7]))
    est = Trajectory(curvy.stamps, T_off @ curvy.poses)
    r = evaluate(curvy, est)
    assert r.ate_se3.rmse < 1e-9 and r.ate_sim3.rmse < 1e-9
    assert r.ate_se3.alignment.s == 1.0
    assert np.allclose(r.ate_se3.alignment.R, T_off[:3, :3].T, atol=1e-9)
    assert r.rte < 1e-9 and r.rre < 1e-7 and r.scale_drift.d_scale < 1e-12
    assert ate(curvy, est, align=Align.NONE).rmse > 5.0


def test_planar_offset_vanishes_after_se2_alignment():
    gt = curvy_path(se3=False)
    est = Trajectory(gt.stamps, se2(5.0, -3.0, 0.8) @ gt.poses)
    assert ate(gt, est, align="se2").rmse < 1e-9
    assert ate(gt, est, align=Align.SIM2).rmse < 1e-9
    assert ate(gt, est, align="none").rmse > 1.0


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("with_scale", [False, True])
def test_umeyama_recovers_a_known_transform(d, with_scale):
    rng = np.random.default_rng(d + 2 * with_scale)
    x = rng.normal(size=(50, d)) * 10
    R = so3_exp(rng.normal(size=3)) if d == 3 else se2(0, 0, 1.2)[:2, :2]
    s = 0.7 if with_scale else 1.0
    t = rng.normal(size=d)
    y = s * x @ R.T + t
    sim = umeyama(x, y, with_scale=with_scale)
    assert np.allclose(sim.R, R, atol=1e-10) and np.allclose(sim.t, t, atol=1e-9)
    assert sim.s == pytest.approx(s, rel=1e-12)
    assert np.linalg.det(sim.R) == pytest.approx(1.0)


def test_umeyama_is_a_least_squares_minimum_with_noise():
    """No small perturbation of the solution lowers the cost; R stays proper."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(40, 3))
    y = -x + rng.normal(scale=0.3, size=x.shape)  # a reflection plus noise: must not return det -1
    sim = umeyama(x, y, with_scale=True)
    assert np.linalg.det(sim.R) == pytest.approx(1.0)

    def cost(s, R, t):
        return np.sum((y - s * x @ R.T - t) ** 2)

    c0 = cost(sim.s, sim.R, sim.t)
    for _ in range(200):
        dR = so3_exp(rng.normal(scale=1e-3, size=3))
        assert cost(sim.s * (1 + rng.normal(scale=1e-3)), dR @ sim.R, sim.t + rng.normal(scale=1e-3, size=3)) >= c0


def test_umeyama_collinear_points_still_align(line):
    est = Trajectory(line.stamps, se3_exp(np.array([1.0, 2.0, 0.0, 0.0, 0.0, 0.5])) @ _lift(line.poses))
    assert ate(line, est).rmse < 1e-9


def _lift(P2):
    from bevfg.geometry import se2_to_se3

    return se2_to_se3(P2)


def test_scale_by_first_m_restores_metric_scale(curvy):
    est = _scaled(curvy, 0.5)
    res = scale_by_first_m(curvy, est, first_m=10.0)
    assert res.scale == pytest.approx(2.0, rel=1e-12)
    assert res.frame == 10 and res.gt_length_m == pytest.approx(10.0, abs=0.01)
    r = evaluate(curvy, est, scale_first_m=10.0)
    assert r.ate_se3.rmse < 1e-9 and r.rte < 1e-9
    assert r.row()["scale"] == pytest.approx(2.0)
    with pytest.raises(EvalError, match="only"):
        scale_by_first_m(curvy, est, first_m=1e6)
    still = Trajectory(curvy.stamps, np.repeat(curvy.poses[:1], len(curvy), axis=0))
    with pytest.raises(EvalError, match="does not move"):
        scale_by_first_m(curvy, still)


def test_scale_segments_and_dscale_definition():
    dist = np.array([0.0, 4.0, 9.9, 10.0, 25.0, 31.0, 39.0])
    first, last = scale_segments(dist, 10.0)
    # boundaries: first frame with dist >= 0, 10, 20, 30 -> 0, 3, 4, 5 (40 m not reached)
    assert first.tolist() == [0, 3, 4] and last.tolist() == [3, 4, 5]
    gt = straight_line(101)
    P = gt.poses.copy()
    # x_k = 1.2 k up to frame 50 (x_50 = 60), then x_k = k + 10: the first five 10 m segments
    # are stretched by 1.2, the other five have the right length.
    P[:, 0, 2] = np.where(np.arange(101) <= 50, 1.2 * np.arange(101), np.arange(101) + 10.0)
    sd = scale_drift(gt, Trajectory(gt.stamps, P), segment_m=10.0)
    assert sd.n_segments == 10 and sd.n_skipped == 0
    assert sd.first.tolist() == list(range(0, 100, 10)) and sd.last.tolist() == list(range(10, 101, 10))
    assert np.allclose(sd.log2_ratio, [np.log2(1.2)] * 5 + [0.0] * 5, atol=1e-12)
    assert sd.d_scale == pytest.approx(0.5 * np.log2(1.2), rel=1e-12)
    assert np.allclose(sd.dist_mid_m, np.arange(5, 100, 10))


def test_zero_motion_estimate_is_infinite_dscale_not_nan(curvy):
    still = Trajectory(curvy.stamps, np.repeat(curvy.poses[:1], len(curvy), axis=0))
    r = evaluate(curvy, still)
    assert r.scale_drift.d_scale == np.inf
    assert r.row()["d_scale"] is None
    assert any("infinite" in n for n in r.notes)
    assert r.rte == pytest.approx(100.0, rel=0.05)  # every segment's motion is missed
    text = json.dumps(r.to_dict(), allow_nan=False)
    assert "NaN" not in text


def test_short_sequence_uses_lengths_that_fit():
    gt = straight_line(61)  # 60 m, like the KITTI 06 snippet
    est = _scaled(gt, 1.05)
    r = evaluate(gt, est)
    assert r.lengths_source == "auto-short"
    assert r.lengths_m == (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
    assert any("shorter than 200 m" in n for n in r.notes)
    assert all(v is not None and np.isfinite(v) for k, v in r.row().items() if k not in ("scale", "lengths_m"))
    r = evaluate(gt, est, lengths=[10, 20, 30, 40, 50, 60, 70, 80])
    assert r.lengths_source == "user" and r.lengths_m == (10.0, 20.0, 30.0, 40.0, 50.0)
    assert any("60,70,80" in n for n in r.notes)
    assert r.rte3d.lengths_skipped == (60.0, 70.0, 80.0)
    # 107 m (the KITTI raw drive): 100 m would fit once; short lengths instead
    r = evaluate(straight_line(108), _scaled(straight_line(108), 1.05))
    assert r.lengths_source == "auto-short" and r.lengths_m == tuple(float(v) for v in range(10, 81, 10))
    # 300 m: the KITTI lengths that fit, the rest named
    gt = straight_line(301)
    r = evaluate(gt, _scaled(gt, 1.05))
    assert r.lengths_source == "kitti" and r.lengths_m == (100.0, 200.0)
    assert any("300,400" in n for n in r.notes)
    with pytest.raises(EvalError, match="no segment fits"):
        rte_rre(gt, gt, lengths=[500])


def test_short_lengths_are_round():
    assert short_lengths(60.0) == (5, 10, 15, 20, 25, 30, 35, 40)
    assert short_lengths(95.0) == (10, 20, 30, 40, 50, 60, 70, 80)
    assert max(short_lengths(3.3)) < 3.3
    with pytest.raises(EvalError, match="does not move"):
        short_lengths(0.0)


def test_log2_ratio():
    assert log2_ratio(2.0, 1.0) == pytest.approx(1.0, abs=1e-5)
    assert log2_ratio(0.0, 0.0) == 0.0


def test_table_and_json(curvy):
    rows = {"perfect": evaluate(curvy, curvy), "scaled": evaluate(curvy, _scaled(curvy, 1.1))}
    table = format_table(rows)
    lines = table.splitlines()
    assert "RTE %" in lines[0] and "D_scale" in lines[0] and "log2(SE3/Sim3)" in lines[0]
    assert lines[2].startswith("perfect") and lines[3].startswith("scaled")
    assert "scale" not in re.split(r"\s{2,}", lines[0])  # no row was scaled by the first metres: column left out
    d = rows["scaled"].to_dict()
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back["scale_drift"]["d_scale"] == pytest.approx(np.log2(1.1))
    assert back["rte3d"]["per_length"][0]["length_m"] == 100.0
    assert back["lengths_source"] == "kitti"
