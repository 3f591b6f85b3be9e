"""Cross-check on the real KITTI 00 ground truth (4541 poses) with perturbed estimates.

Oracles: evo (APE after SE(3)/Sim(3) Umeyama alignment, and its timestamp association)
and a straightforward re-implementation of the KITTI devkit loop written here.
"""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest

from bevfg.eval import Align, associate, ate, evaluate, rte_rre
from bevfg.geometry import camera_to_body, se3_exp, se3_inverse, se3_to_se2
from bevfg.io import read_kitti_poses, read_times
from bevfg.types import Trajectory

evo_traj = pytest.importorskip("evo.core.trajectory")
evo_metrics = pytest.importorskip("evo.core.metrics")
evo_sync = pytest.importorskip("evo.core.sync")


@pytest.fixture(scope="module")
def kitti00(shared_data):
    T_wc = read_kitti_poses(shared_data / "kitti_gt" / "00.txt")
    stamps = read_times(shared_data / "kitti_gt" / "00_times.txt")
    assert len(T_wc) == 4541
    return Trajectory(stamps, T_wc)


def _perturb(T: np.ndarray, seed: int, scale_drift: float = 0.0) -> np.ndarray:
    """Chain the ground-truth steps with noise (and a slowly drifting scale)."""
    rng = np.random.default_rng(seed)
    steps = se3_inverse(T[:-1]) @ T[1:]
    sigma = np.array([0.02, 0.01, 0.01, 0.0005, 0.002, 0.0005])
    steps = steps @ se3_exp(rng.normal(size=(len(steps), 6)) * sigma)
    steps[:, :3, 3] *= (1.0 + scale_drift * np.linspace(0, 1, len(steps)))[:, None]
    out = [T[0]]
    for s in steps:
        out.append(out[-1] @ s)
    return _orthonormalise(np.array(out))


def _orthonormalise(T: np.ndarray) -> np.ndarray:
    """Nearest rotations (SVD): chaining 4540 steps leaves ~1e-3 of non-orthonormality."""
    U, _, Vt = np.linalg.svd(T[:, :3, :3])
    out = T.copy()
    out[:, :3, :3] = U @ Vt
    return out


def _evo(traj: Trajectory):
    return evo_traj.PoseTrajectory3D(poses_se3=list(traj.poses), timestamps=traj.stamps.copy())


def _evo_ape(ref: Trajectory, est: Trajectory, correct_scale: bool) -> tuple[float, float]:
    r, e = _evo(ref), copy.deepcopy(_evo(est))
    e.align(r, correct_scale=correct_scale)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((r, e))
    return ape.get_statistic(evo_metrics.StatisticsType.rmse), ape.get_statistic(evo_metrics.StatisticsType.mean)


def devkit_loop(T_gt, T_est, lengths, step=10, planar=False):
    """The KITTI devkit's calcSequenceErrors, written as plainly as possible (quadratic)."""
    inv = np.linalg.inv  # the devkit's Matrix::inv
    d = T_gt.shape[-1] - 1
    dist = [0.0]
    for i in range(1, len(T_gt)):
        dist.append(dist[-1] + float(np.linalg.norm(T_gt[i, :d, d] - T_gt[i - 1, :d, d])))
    errs = []  # (first, len, t_err / len, r_err / len)
    for first in range(0, len(T_gt), step):
        for length in lengths:
            last = -1
            for i in range(first, len(dist)):
                if dist[i] > dist[first] + length:
                    last = i
                    break
            if last == -1:
                continue
            delta_gt = inv(T_gt[first]) @ T_gt[last]
            delta_est = inv(T_est[first]) @ T_est[last]
            E = inv(delta_est) @ delta_gt
            if planar:
                r = abs(np.arctan2(E[1, 0], E[0, 0]))
            else:
                r = np.arccos(max(min(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), 1.0), -1.0))
            t = float(np.linalg.norm(E[:d, d]))
            errs.append((first, length, t / length, r / length))
    errs = np.array(errs)
    # devkit stats: mean t_err/len (m/m) and r_err/len (rad/m) over all segments;
    # reported here as % and deg/100 m.
    return errs, errs[:, 2].mean() * 100, errs[:, 3].mean() * 180 / np.pi * 100


@pytest.mark.parametrize("align,correct_scale", [(Align.SE3, False), (Align.SIM3, True)])
@pytest.mark.parametrize("drift", [0.0, 0.08])
def test_ate_matches_evo_ape(kitti00, align, correct_scale, drift):
    est = Trajectory(kitti00.stamps, _perturb(kitti00.poses, seed=1, scale_drift=drift))
    ours = ate(kitti00, est, align=align)
    rmse, mean = _evo_ape(kitti00, est, correct_scale)
    assert rmse > 1.0  # a real error, not a trivially zero one
    assert ours.rmse == pytest.approx(rmse, rel=1e-6)
    assert ours.mean == pytest.approx(mean, rel=1e-6)


def test_time_association_matches_evo(kitti00):
    rng = np.random.default_rng(5)
    keep = np.sort(rng.choice(len(kitti00), size=3000, replace=False))
    stamps = kitti00.stamps[keep] + rng.uniform(-0.004, 0.004, len(keep)) + 0.02 * (rng.random(len(keep)) < 0.05)
    est = Trajectory(stamps, _perturb(kitti00.poses, seed=2)[keep])
    a = associate(kitti00, est, by="time", tol=0.01)
    r_evo, e_evo = evo_sync.associate_trajectories(_evo(kitti00), _evo(est), max_diff=0.01)
    assert a.n_matched == r_evo.num_poses and 2500 < a.n_matched < 3000
    assert np.allclose(a.gt.stamps, r_evo.timestamps) and np.allclose(a.est.stamps, e_evo.timestamps)
    ours = ate(a.gt, a.est, align="sim3")
    rmse, _ = _evo_ape(Trajectory(r_evo.timestamps, np.array(r_evo.poses_se3)), a.est, True)
    assert ours.rmse == pytest.approx(rmse, rel=1e-6)


def test_rte_rre_match_the_devkit_loop(kitti00):
    est = _perturb(kitti00.poses, seed=3, scale_drift=0.05)
    lengths = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
    errs, rte, rre = devkit_loop(kitti00.poses, est, lengths)  # on camera poses, as the devkit
    ours = rte_rre(kitti00.poses, est, lengths=lengths)
    assert ours.n_segments == len(errs)
    assert rte > 0.5 and rre > 0.05
    assert ours.rte_pct == pytest.approx(rte, rel=1e-9)
    assert ours.rre_deg_per_100m == pytest.approx(rre, rel=1e-6)
    for p in ours.per_length:
        m = errs[:, 1] == p.length_m
        assert p.n_segments == m.sum()
        assert p.rte_pct == pytest.approx(errs[m, 2].mean() * 100, rel=1e-9)
    # planar: both projected to the ground plane as body poses
    G2, E2 = se3_to_se2(camera_to_body(kitti00.poses)), se3_to_se2(camera_to_body(est))
    errs2, rte2, rre2 = devkit_loop(G2, E2, lengths, planar=True)
    ours2 = rte_rre(G2, E2, lengths=lengths, planar=True)
    assert ours2.n_segments == len(errs2)
    assert ours2.rte_pct == pytest.approx(rte2, rel=1e-9)
    assert ours2.rre_deg_per_100m == pytest.approx(rre2, rel=1e-9)
    body = rte_rre(camera_to_body(kitti00.poses), camera_to_body(est), lengths=lengths, planar=True)
    assert body.rte_pct == pytest.approx(rte2, rel=1e-9)  # SE(3) input projected inside


def test_all_metrics_on_4541_poses_under_2_s(kitti00):
    gt = Trajectory(kitti00.stamps, camera_to_body(kitti00.poses))
    est = Trajectory(kitti00.stamps, camera_to_body(_perturb(kitti00.poses, seed=4, scale_drift=0.05)))
    evaluate(gt, est)  # warm-up (imports, caches)
    t0 = time.perf_counter()
    r = evaluate(gt, est, scale_first_m=10.0)
    elapsed = time.perf_counter() - t0
    assert elapsed < 2.0, f"evaluate took {elapsed:.2f} s"
    assert r.planar and r.rte2d is not None and r.lengths_m == tuple(float(v) for v in range(100, 801, 100))
    assert r.n_matched == 4541 and r.scale_drift.n_segments > 300


def test_camera_frame_ground_truth_is_not_taken_as_planar(kitti00):
    r = evaluate(kitti00, Trajectory(kitti00.stamps, _perturb(kitti00.poses, seed=6)))
    assert not r.planar and r.rte2d is None
    assert any("camera frame" in n for n in r.notes)


def test_rre_is_robust_to_nearly_orthonormal_rotations(kitti00):
    """The devkit's arccos((tr R - 1) / 2) turns a rotation's non-orthonormality eps into an
    angle of ~sqrt(eps); our atan2 form does not. An estimate with 1e-3 of non-orthonormality
    gives the RRE of its orthonormalised self."""
    est = _perturb(kitti00.poses, seed=3, scale_drift=0.05)
    rng = np.random.default_rng(0)
    sloppy = est.copy()
    sloppy[:, :3, :3] += rng.normal(scale=3e-4, size=(len(est), 3, 3))
    lengths = (100.0, 400.0, 800.0)
    clean = rte_rre(kitti00.poses, est, lengths=lengths)
    assert rte_rre(kitti00.poses, sloppy, lengths=lengths).rre_deg_per_100m == pytest.approx(
        clean.rre_deg_per_100m, rel=1e-3
    )
    _, _, rre_devkit = devkit_loop(kitti00.poses, sloppy, lengths)
    assert abs(rre_devkit / clean.rre_deg_per_100m - 1) > 1e-2  # the devkit formula is thrown off
