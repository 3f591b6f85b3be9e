"""Classic features on a BEV image: detection, ORB matching, and KLT tracking seeded by a guess.

The ``ipm`` front ends find each frame's features here (GFTT corners for KLT, or ORB keypoints
and descriptors) and the correspondences of two frames, in BEV pixels (u, v): ORB descriptors
matched mutually with a ratio test, or corners of frame i tracked into frame j by pyramidal
Lucas-Kanade with a forward-backward check, each starting from a guess (a template search's
shift, or where a prior motion puts it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["IpmFrame", "detect", "match_orb", "seed_shift", "track_klt"]


@dataclass(frozen=True)
class IpmFrame:
    """What an ``ipm`` front end keeps of one frame.

    Attributes:
        bev: (rows, cols) uint8 grayscale BEV image.
        kpts: (N, 2) float32 BEV pixel coordinates (u, v) of detected features.
        desc: (N, 32) uint8 ORB descriptors, or None for the KLT matcher.
    """

    bev: np.ndarray
    kpts: np.ndarray
    desc: np.ndarray | None


def detect(bev: np.ndarray, mask: np.ndarray, orb: cv2.ORB | None, max_features: int) -> IpmFrame:
    """Features of one (rows, cols) uint8 BEV image inside ``mask``: ORB with ``orb``, else GFTT corners."""
    desc = None
    if orb is not None:
        kps, desc = orb.detectAndCompute(bev, mask)
        kpts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
        if desc is None:
            desc = np.zeros((0, 32), np.uint8)
    else:
        c = cv2.goodFeaturesToTrack(bev, max_features, 0.005, 5, mask=mask, blockSize=7)
        kpts = np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2).astype(np.float32)
    return IpmFrame(bev, kpts, desc)


def match_orb(fi: IpmFrame, fj: IpmFrame) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Mutual nearest-neighbour ORB matches with a 0.85 ratio test: BEV pixels (M, 2) in i and j."""
    diag = {"n_kpts_i": float(len(fi.kpts)), "n_kpts_j": float(len(fj.kpts))}
    empty = np.zeros((0, 2)), np.zeros((0, 2)), diag
    if len(fi.kpts) < 2 or len(fj.kpts) < 2:
        return empty
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(fi.desc, fj.desc, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(fj.desc, fi.desc, k=1) if m}
    pairs = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in knn
        if len(m) == 2 and m[0].distance < 0.85 * m[1].distance and back.get(m[0].trainIdx) == m[0].queryIdx
    ]
    if not pairs:
        return empty
    ia, ja = np.array(pairs).T
    return fi.kpts[ia].astype(np.float64), fj.kpts[ja].astype(np.float64), diag


def seed_shift(bev_i: np.ndarray, bev_j: np.ndarray, mask: np.ndarray, m: int) -> tuple[np.ndarray, float]:
    """Shift (du, dv) BEV pixels of frame i's content in frame j, and its NCC score.

    Template search (normalised cross-correlation, at half resolution) of a band of frame i's
    visible rows (``mask`` (rows, cols) uint8) in frame j, over ±``m`` half-resolution pixels.
    """
    half_i, half_j = cv2.pyrDown(bev_i), cv2.pyrDown(bev_j)
    vis = cv2.pyrDown(mask) > 0
    r_idx = np.nonzero(vis.any(axis=1))[0]
    c_idx = np.nonzero(vis.any(axis=0))[0]
    if len(r_idx) < 3 * m or len(c_idx) < 8:
        return np.zeros(2), 0.0
    # A band of rows inside the visible range with room to move: m/2 rows above it
    # (reversing) and m below it (driving forward moves the ground towards the car).
    r0 = int(r_idx[0]) + m // 2
    r1 = int(r_idx[-1]) + 1 - m
    if r1 - r0 < 8:
        return np.zeros(2), 0.0
    band = vis[r0:r1]
    cols_ok = np.nonzero(band.all(axis=0))[0]
    if len(cols_ok) < 16:
        return np.zeros(2), 0.0
    c0, c1 = int(cols_ok[0]) + m // 2, int(cols_ok[-1]) + 1 - m // 2
    if c1 - c0 < 16:
        return np.zeros(2), 0.0
    tmpl = half_i[r0:r1, c0:c1]
    sr0, sr1 = max(r0 - m, 0), min(r1 + m, half_j.shape[0])
    sc0, sc1 = max(c0 - m // 2, 0), min(c1 + m // 2, half_j.shape[1])
    search = half_j[sr0:sr1, sc0:sc1]
    if float(tmpl.std()) < 1.0:
        return np.zeros(2), 0.0
    ncc = cv2.matchTemplate(search, tmpl, cv2.TM_CCOEFF_NORMED)
    _, score, _, loc = cv2.minMaxLoc(ncc)
    du = 2.0 * (loc[0] + sc0 - c0)
    dv = 2.0 * (loc[1] + sr0 - r0)
    return np.array([du, dv]), float(score)


def track_klt(fi: IpmFrame, fj: IpmFrame, guess: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame i's corners tracked into frame j from ``guess`` (N, 1, 2) float32: BEV pixels (M, 2) in i and j.

    Pyramidal Lucas-Kanade (21x21 window, 2 levels) forward and back; a track is kept when both
    converge, it returns within 1 px, and it ends inside ``mask`` (rows, cols) uint8.
    """
    p0 = fi.kpts.reshape(-1, 1, 2)
    term = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    lk = {"winSize": (21, 21), "maxLevel": 2, "criteria": term}
    use = cv2.OPTFLOW_USE_INITIAL_FLOW
    p1, st, _ = cv2.calcOpticalFlowPyrLK(fi.bev, fj.bev, p0, guess.copy(), flags=use, **lk)
    p1b, st_b, _ = cv2.calcOpticalFlowPyrLK(fj.bev, fi.bev, p1, p0.copy(), flags=use, **lk)
    p0, p1, p1b = p0.reshape(-1, 2), p1.reshape(-1, 2), p1b.reshape(-1, 2)
    good = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(p1b - p0, axis=1) < 1.0)
    rows, cols = mask.shape
    ui, vi = np.round(p1[:, 0]).astype(int), np.round(p1[:, 1]).astype(int)
    good &= (ui >= 0) & (ui < cols) & (vi >= 0) & (vi < rows)
    good[good] &= mask[vi[good], ui[good]] > 0
    return p0[good].astype(np.float64), p1[good].astype(np.float64)
