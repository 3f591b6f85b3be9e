"""How well can the simulator's ground texture give a step at all?

A classical, training-free reference for the forward-motion study: each frame is warped onto
the ground plane of its own levelled frame (the body's x, y and yaw on the flat ground,
z = 0) through the camera's **true** pose in it — the body's pitch, roll and height jitter
from the ground truth, or, for comparison, the nominal mount — and each step (frames
``--stride`` apart, as the study's) is the 2-D rigid motion that aligns the two bird's-eye
images:

- ``klt``: GFTT corners of frame i's BEV tracked into frame j's by pyramidal Lucas-Kanade
  (seeded by phase correlation, forward-backward check), metric weighted Procrustes in
  RANSAC (``bevfg.frontends.procrustes.ransac_procrustes``, 5 cm per match);
- ``ecc``: the ``klt`` motion refined by dense ECC alignment of the two BEV images
  (``cv2.findTransformECC``, Euclidean), every ground pixel of the window at once.

No GT motion enters an estimate; only the attitude (``true`` rows: the sequence reader's
ground-levelled poses, ``bevfg.geometry.ground_plane_frame``). The BEV window is
x 7–24 m ahead, |y| ≤ 4.5 m (inside the camera's view in both frames), 0.05 m per pixel; it
holds road, kerbs and whatever stands on it (parked and moving cars are not masked out:
RANSAC rejects them, ECC does not). Rows at the native 640x192 and at 320x96 (the image-only
model's input). Errors as the study's (``bevfg.eval.steps.step_errors``), plus the median of
the per-step relative errors (the mean is the study's, which failures dominate).

With ``--model CKPT`` (a levelled network checkpoint) the network's steps on the same frames
(lifted at the same true attitude) are compared with the native ``klt`` ones: the spread of
their forward errors on the steps where ``klt`` is within 0.4 m, and the correlation of the
two errors (near 1: the hard steps are hard for both, the images' limit; near 0: each
method's own noise).

    .venv/bin/python -m experiments.diagnoses.ground_alignment_oracle data/sim/sequences/3? \
        --model models/bevdwpvo-cpu-level/model.pt --out experiments/diagnoses/ground_alignment_oracle.md
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from bevfg.data import open_sequence
from bevfg.eval.steps import gt_steps, step_errors
from bevfg.frontends.ground import BevGrid, bev_homography
from bevfg.frontends.procrustes import ransac_procrustes
from bevfg.geometry import se2_inverse, se2_xyt, se3_inverse

GRID = BevGrid(res=0.05, x_min=7.0, x_max=24.0, y_min=-4.5, y_max=4.5)
MATCH_SIGMA_M = 0.05


def levelled_camera(camera, T_wb: np.ndarray | None, gt_se2: np.ndarray | None):
    """The camera posed in the frame's levelled ground frame (true attitude and height), or as mounted."""
    if T_wb is None:
        return camera
    T_wl = np.eye(4)
    T_wl[:2, :2], T_wl[:2, 3] = gt_se2[:2, :2], gt_se2[:2, 2]
    return replace(camera, T_body_cam=se3_inverse(T_wl) @ T_wb @ np.asarray(camera.T_body_cam))


def warp_bev(gray: np.ndarray, camera) -> tuple[np.ndarray, np.ndarray]:
    """Grey image -> (BEV float32 (rows, cols), visible mask uint8) on GRID."""
    H = bev_homography(camera, GRID)
    rows, cols = GRID.shape
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    bev = cv2.warpPerspective(gray.astype(np.float32), H, (cols, rows), flags=flags)
    ones = np.ones_like(gray, dtype=np.uint8)
    vis = cv2.warpPerspective(ones, H, (cols, rows), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
    return bev, cv2.erode(vis, np.ones((5, 5), np.uint8))


def px_to_metric(W_px: np.ndarray) -> np.ndarray:
    """A rigid map of BEV pixels (2x3 or 3x3) -> the same map in body metres (3x3)."""
    A = GRID.A_body_px
    W = np.vstack([W_px[:2], [0.0, 0.0, 1.0]])
    return A @ W @ np.linalg.inv(A)


def klt_step(bev_i, bev_j, vis_j, rng) -> tuple[np.ndarray, bool, int]:
    """T_ij (3, 3) from tracked BEV corners, ok, inliers."""
    u8_i, u8_j = (np.clip(b, 0, 255).astype(np.uint8) for b in (bev_i, bev_j))
    pts = cv2.goodFeaturesToTrack(u8_i, maxCorners=600, qualityLevel=0.005, minDistance=6, blockSize=7)
    if pts is None or len(pts) < 10:
        return np.eye(3), False, 0
    win = cv2.createHanningWindow(bev_i.shape[::-1], cv2.CV_32F)
    (du, dv), _ = cv2.phaseCorrelate(bev_i - bev_i.mean(), bev_j - bev_j.mean(), win)
    guess = (pts + np.float32([du, dv])).astype(np.float32)
    lk = {"winSize": (21, 21), "maxLevel": 3, "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.01)}
    p1, st, _ = cv2.calcOpticalFlowPyrLK(u8_i, u8_j, pts, guess.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
    p0b, st_b, _ = cv2.calcOpticalFlowPyrLK(u8_j, u8_i, p1, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
    p0, p1, p0b = pts.reshape(-1, 2), p1.reshape(-1, 2), p0b.reshape(-1, 2)
    good = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(p0b - p0, axis=1) < 0.5)
    ui, vi = np.round(p1[:, 0]).astype(int), np.round(p1[:, 1]).astype(int)
    rows, cols = vis_j.shape
    good &= (ui >= 0) & (ui < cols) & (vi >= 0) & (vi < rows)
    good[good] &= vis_j[vi[good], ui[good]] > 0
    p_i, q_j = GRID.to_body(p0[good]), GRID.to_body(p1[good])  # the same ground point in frames i and j
    res = ransac_procrustes(p_i, q_j, np.full(len(p_i), MATCH_SIGMA_M**2), rng=rng)
    return res.T_ij, res.ok, int(res.inliers.sum())


def ecc_step(bev_i, bev_j, vis_j, T_ij: np.ndarray) -> tuple[np.ndarray, bool]:
    """Dense ECC refinement of T_ij (3, 3): BEV_i(x) ≈ BEV_j(W x) with W the pixel map of T_ij⁻¹."""
    A = GRID.A_body_px
    W = (np.linalg.inv(A) @ se2_inverse(T_ij) @ A)[:2].astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    try:
        _, W = cv2.findTransformECC(bev_i, bev_j, W, cv2.MOTION_EUCLIDEAN, crit, vis_j, 3)
    except cv2.error:
        return T_ij, False
    return se2_inverse(px_to_metric(W.astype(np.float64))), True


def run_sequence(seq, stride: int, factor: float, attitude: str, seed: int = 0) -> dict[str, np.ndarray]:
    frames = np.arange(0, len(seq), stride)
    cam = seq.camera.resized(round(seq.camera.width * factor), round(seq.camera.height * factor))
    bevs = []
    for k in frames:
        img = cv2.cvtColor(seq.image(int(k)), cv2.COLOR_RGB2GRAY)
        if factor != 1.0:
            img = cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        c = levelled_camera(cam, seq.gt_poses[k], seq.gt_se2[k]) if attitude == "true" else cam
        bevs.append(warp_bev(img, c))
    rng = np.random.default_rng(seed)
    out = {"klt": [], "ecc": []}
    n_fail = {"klt": 0, "ecc": 0}
    for (bi, _), (bj, vj) in itertools.pairwise(bevs):
        T, ok, _ = klt_step(bi, bj, vj, rng)
        n_fail["klt"] += not ok
        out["klt"].append(T)
        T2, ok2 = ecc_step(bi, bj, vj, T)
        n_fail["ecc"] += not ok2
        out["ecc"].append(T2)
    gt = gt_steps(seq.gt_se2, frames)
    return {k: np.stack(v) for k, v in out.items()} | {"gt": gt, "fail": n_fail}


def median_rel_pct(gt: np.ndarray, est: np.ndarray, min_step_m: float = 0.05) -> float:
    """Median over moving steps of |t_est - t_gt| / |t_gt|, percent."""
    g, e = se2_xyt(gt), se2_xyt(est)
    length = np.linalg.norm(g[:, :2], axis=1)
    moving = length > min_step_m
    return float(100 * np.median(np.linalg.norm(e[moving, :2] - g[moving, :2], axis=1) / length[moving]))


def compare_network(ckpt: str, seqs, klt_runs, stride: int) -> list[str]:
    """Markdown lines: the network's forward errors against the native klt ones, step by step."""
    import torch

    from network.checkpoint import model_from_checkpoint
    from network.heldout import predict_steps

    model, _ = model_from_checkpoint(ckpt)
    lines = [
        f"Network `{ckpt}` (true attitude) against native `klt`, forward error on the steps where klt is within 0.4 m:",
        "",
        "| sequence | network t err % | klt t err % | steps | network fwd err std m | klt fwd err std m "
        "| correlation |",
        "|---|---|---|---|---|---|---|",
    ]
    for seq, run in zip(seqs, klt_runs, strict=True):
        with torch.no_grad():
            _, steps = predict_steps(model, seq, stride, attitude="true")
        g, n, k = se2_xyt(run["gt"]), se2_xyt(steps), se2_xyt(run["klt"])
        good = (np.linalg.norm(k[:, :2] - g[:, :2], axis=1) < 0.4) & (np.linalg.norm(g[:, :2], axis=1) > 0.05)
        en, ek = n[good, 0] - g[good, 0], k[good, 0] - g[good, 0]
        lines.append(
            f"| {seq.name} | {step_errors(run['gt'], steps).trans_err_pct:.1f} "
            f"| {step_errors(run['gt'], run['klt']).trans_err_pct:.1f} | {good.sum()}/{len(g)} "
            f"| {en.std():.3f} | {ek.std():.3f} | {np.corrcoef(en, ek)[0, 1]:.2f} |"
        )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", help="simulator sequences with ground-truth attitude")
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--model", help="a levelled network checkpoint to compare on the same steps")
    ap.add_argument("--out", help="write the markdown report here too")
    args = ap.parse_args(argv)
    seqs = [open_sequence(p) for p in args.sequences]
    lines = [
        "# Ground alignment with known geometry",
        "",
        "`.venv/bin/python -m experiments.diagnoses.ground_alignment_oracle "
        f"{' '.join(args.sequences)} --stride {args.stride}" + (f" --model {args.model}`" if args.model else "`"),
        "",
        f"BEV window x {GRID.x_min:g}–{GRID.x_max:g} m, |y| ≤ {GRID.y_max:g} m, {GRID.res:g} m/px; "
        f"steps {args.stride} frames apart; errors pooled over {len(seqs)} sequences.",
        "",
        "| input | attitude | method | step t err % | median step err % | step fwd err % | step yaw err deg "
        "| failed | per sequence t err % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    native_klt = None
    for factor, label in ((1.0, "native"), (0.5, "half")):
        for attitude in ("true", "nominal"):
            t0 = time.time()
            runs = [run_sequence(s, args.stride, factor, attitude) for s in seqs]
            if factor == 1.0 and attitude == "true":
                native_klt = runs
            for method in ("klt", "ecc"):
                gt = np.concatenate([r["gt"] for r in runs])
                est = np.concatenate([r[method] for r in runs])
                e = step_errors(gt, est)
                per = ", ".join(f"{step_errors(r['gt'], r[method]).trans_err_pct:.1f}" for r in runs)
                fails = sum(r["fail"][method] for r in runs)
                size = f"{round(seqs[0].camera.width * factor)}x{round(seqs[0].camera.height * factor)}"
                lines.append(
                    f"| {size} ({label}) | {attitude} | {method} | {e.trans_err_pct:.1f} "
                    f"| {median_rel_pct(gt, est):.1f} | {e.forward_err_pct:.1f} "
                    f"| {e.yaw_err_deg:.3f} | {fails}/{len(gt)} | {per} |"
                )
            print(f"[{label} {attitude}: {time.time() - t0:.0f} s]", file=sys.stderr, flush=True)
    if args.model:
        lines += ["", *compare_network(args.model, seqs, native_klt, args.stride)]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
