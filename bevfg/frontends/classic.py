"""``classic``: OpenCV monocular visual odometry (the ORB-SLAM3-style row of the paper's tables).

For a frame pair (i, j): features of frame i are found in frame j (GFTT corners tracked
by pyramidal Lucas-Kanade, or ORB descriptors matched with a ratio test), the essential
matrix is estimated robustly (five-point in MAGSAC++, ``cv2.findEssentialMat``; plain RANSAC
was 5-10° worse in translation direction with ORB on rendered pairs) and decomposed by
``cv2.recoverPose`` into the 6-DoF camera motion, which is conjugated into the body frame
(``T_body_cam``) and projected onto the ground plane (``se3_to_se2``).

A monocular pair has no metric scale (``metric_scale = False``, no covariance). Two
scale policies:

- ``scale="unit"``: every T_ij has a unit-norm translation (each edge one "step").
- ``scale="triangulated"`` (default), classic monocular VO: the inlier matches of a pair
  are triangulated with a unit baseline; a frame's triangulated points are stored in its
  :class:`ClassicFrame` in the chain's scale, and the next pair that starts at that frame
  takes its scale from the depth ratios of the points it shares with them (median). The
  first pair sets the unit. Edges into the same frame from further back (k-2, k), (k-3, k)
  are scaled the same way from their own first frame, so all edges of the window share
  one (drifting) scale. A pair whose first frame has no stored structure falls back to
  the last scale per frame step. The scale therefore depends on the order of calls: the
  pipeline's (k-1, k) first, then skip edges, gives the chain described here.

Evaluate with the paper's protocol, scaled by the first 10 m of ground truth
(``bevfg.eval.evaluate(..., scale_first_m=10)``); scale drift is what this row shows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.frontends.images import gray_uint8
from bevfg.geometry import camera_to_body, se2_xyt, se3, se3_inverse, se3_to_se2
from bevfg.types import Camera, MatchFailure, RelativePose

__all__ = ["ClassicFrame", "ClassicFrontEnd", "camera_motion_to_body"]


def camera_motion_to_body(R_ji: np.ndarray, t_ji: np.ndarray, T_body_cam: np.ndarray) -> np.ndarray:
    """Camera motion from ``recoverPose`` -> body relative pose T_ij (4, 4).

    ``recoverPose`` gives ``x_cj = R_ji x_ci + t_ji`` (camera i points in camera j), i.e.
    ``T_cj_ci``; the pose of camera j seen from camera i is its inverse, and the body
    relative pose is the conjugation ``T_bc T_ci_cj T_bc⁻¹`` (:func:`bevfg.geometry.camera_to_body`).

    Args:
        R_ji: (3, 3) rotation; t_ji: (3,) translation (any scale).
        T_body_cam: (4, 4) camera-to-body transform.
    """
    T_cj_ci = se3(np.asarray(R_ji, dtype=np.float64), np.asarray(t_ji, dtype=np.float64).reshape(3))
    return camera_to_body(se3_inverse(T_cj_ci), T_body_cam)


@dataclass
class ClassicFrame:
    """What :class:`ClassicFrontEnd` keeps of one frame.

    Attributes:
        gray: (H, W) uint8 image (KLT tracking).
        kpts: (N, 2) float32 pixel coordinates of the detected features.
        desc: (N, 32) uint8 ORB descriptors, or None for KLT.
        struct_px: (M, 2) pixels of triangulated points of this frame (set by ``match``).
        struct_depth: (M,) their depths along the optical axis, in the chain's scale units.
    """

    gray: np.ndarray
    kpts: np.ndarray
    desc: np.ndarray | None
    struct_px: np.ndarray | None = None
    struct_depth: np.ndarray | None = None
    _tree: cKDTree | None = field(default=None, repr=False)

    def set_structure(self, px: np.ndarray, depth: np.ndarray) -> None:
        self.struct_px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        self.struct_depth = np.asarray(depth, dtype=np.float64).reshape(-1)
        self._tree = cKDTree(self.struct_px) if len(self.struct_px) else None

    @property
    def has_structure(self) -> bool:
        return self._tree is not None

    def depth_at(self, px: np.ndarray, radius: float) -> np.ndarray:
        """Stored depth (N,) of the nearest triangulated point within ``radius`` pixels, NaN if none."""
        px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(px), np.nan)
        if self._tree is None or len(px) == 0:
            return out
        d, idx = self._tree.query(px, k=1, distance_upper_bound=radius)
        hit = np.isfinite(d)
        out[hit] = self.struct_depth[idx[hit]]
        return out


class ClassicFrontEnd(FrontEnd):
    """Monocular essential-matrix VO between two frames, projected to SE(2).

    Args:
        camera: camera of the native images given to :meth:`encode`.
        features: ``"klt"`` (GFTT corners tracked by pyramidal LK with a forward-backward
            check) or ``"orb"`` (ORB, mutual nearest neighbours with a ratio test).
        max_features: corners/keypoints per image.
        scale: ``"triangulated"`` (relative scale from shared triangulated points) or
            ``"unit"`` (every T_ij has a unit translation).
        ransac_px: essential-matrix inlier threshold (MAGSAC++), pixels.
        min_matches: fewer matches (or essential inliers) gives ok=False.
        min_parallax_px: median feature displacement below this gives ok=False (no baseline).
    """

    name = "classic"
    description = "OpenCV monocular VO: KLT/ORB, five-point essential matrix in MAGSAC++, no metric scale"
    metric_scale = False
    has_covariance = False

    def __init__(
        self,
        camera: Camera,
        features: str = "klt",
        max_features: int = 2000,
        scale: str = "triangulated",
        ransac_px: float = 1.0,
        min_matches: int = 30,
        min_parallax_px: float = 1.0,
    ):
        if features not in ("klt", "orb"):
            raise BevfgError(f"classic: unknown features {features!r} (klt or orb)")
        if scale not in ("triangulated", "unit"):
            raise BevfgError(f"classic: unknown scale policy {scale!r} (triangulated or unit)")
        self.camera = camera
        self.K = np.asarray(camera.K, dtype=np.float64)
        self.T_body_cam = np.asarray(camera.T_body_cam, dtype=np.float64)
        self.features = features
        self.max_features = int(max_features)
        self.scale = scale
        self.ransac_px = float(ransac_px)
        self.min_matches = int(min_matches)
        self.min_parallax_px = float(min_parallax_px)
        self._orb = cv2.ORB_create(nfeatures=self.max_features)
        self._step_scale = 1.0  # last scale per frame step (fallback)
        self._started = False  # has the first pair (which sets the unit) been matched?

    def describe(self) -> dict:
        return {"name": self.name, "features": self.features, "scale": self.scale}

    # ------------------------------------------------------------------ encode

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        self.check_attitude(attitude)
        gray = gray_uint8(image, "classic")
        desc = None
        if self.features == "orb":
            kps, desc = self._orb.detectAndCompute(gray, None)
            kpts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
            desc = np.zeros((0, 32), np.uint8) if desc is None else desc
        else:
            c = cv2.goodFeaturesToTrack(gray, self.max_features, 0.01, 8, blockSize=7)
            kpts = np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2).astype(np.float32)
        return FrameCode(int(k), float(t), ClassicFrame(gray, kpts, desc))

    # ------------------------------------------------------------------ correspondences

    def correspondences(self, fi: ClassicFrame, fj: ClassicFrame) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixels (M, 2) in frame i and frame j."""
        empty = np.zeros((0, 2)), np.zeros((0, 2))
        if len(fi.kpts) < 2:
            return empty
        if self.features == "orb":
            if len(fj.kpts) < 2:
                return empty
            bf = cv2.BFMatcher(cv2.NORM_HAMMING)
            back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(fj.desc, fi.desc, k=1) if m}
            pairs = [
                (m[0].queryIdx, m[0].trainIdx)
                for m in bf.knnMatch(fi.desc, fj.desc, k=2)
                if len(m) == 2 and m[0].distance < 0.8 * m[1].distance and back.get(m[0].trainIdx) == m[0].queryIdx
            ]
            if not pairs:
                return empty
            ia, ja = np.array(pairs).T
            return fi.kpts[ia].astype(np.float64), fj.kpts[ja].astype(np.float64)
        term = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        lk = {"winSize": (21, 21), "maxLevel": 3, "criteria": term}
        p0 = fi.kpts.reshape(-1, 1, 2)
        p1, st, _ = cv2.calcOpticalFlowPyrLK(fi.gray, fj.gray, p0, None, **lk)
        p0b, st_b, _ = cv2.calcOpticalFlowPyrLK(fj.gray, fi.gray, p1, None, **lk)
        p0, p1, p0b = p0.reshape(-1, 2), p1.reshape(-1, 2), p0b.reshape(-1, 2)
        H, W = fj.gray.shape
        good = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(p0b - p0, axis=1) < 1.0)
        good &= (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1)
        return p0[good].astype(np.float64), p1[good].astype(np.float64)

    # ------------------------------------------------------------------ match

    @staticmethod
    def _failed(code_i: FrameCode, code_j: FrameCode, failure: MatchFailure, diag: dict) -> RelativePose:
        return RelativePose(code_i.k, code_j.k, np.eye(3), None, 0.0, False, diag, failure)

    def _triangulate(self, R: np.ndarray, t: np.ndarray, p_i: np.ndarray, p_j: np.ndarray):
        """Unit-baseline triangulation: depths (N,) in camera i and in camera j, and a validity mask."""
        P_i = self.K @ np.hstack([np.eye(3), np.zeros((3, 1))])
        P_j = self.K @ np.hstack([R, t.reshape(3, 1)])
        X = cv2.triangulatePoints(P_i, P_j, p_i.T, p_j.T)  # (4, N) homogeneous, camera i
        w = X[3]
        ok = np.abs(w) > 1e-12
        X_i = np.where(ok, X[:3] / np.where(ok, w, 1.0), np.nan).T  # (N, 3)
        X_j = X_i @ R.T + t.reshape(1, 3)
        z_i, z_j = X_i[:, 2], X_j[:, 2]
        # Parallax angle between the two rays of each point: small angles give unreliable depths.
        ray_i = X_i / np.linalg.norm(X_i, axis=1, keepdims=True)
        c_j = -R.T @ t.reshape(3)  # camera j centre in camera i
        ray_j = (X_i - c_j) / np.linalg.norm(X_i - c_j, axis=1, keepdims=True)
        parallax = np.degrees(np.arccos(np.clip(np.sum(ray_i * ray_j, axis=1), -1.0, 1.0)))
        valid = ok & (z_i > 0) & (z_j > 0) & (parallax > 0.5) & np.all(np.isfinite(X_i), axis=1)
        return z_i, z_j, valid

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """T_ij (pose of frame j seen from frame i) without metric scale; never raises on image content.

        ``cov`` is None (no covariance); ``prior`` is not used. With ``scale="triangulated"`` this call stores the
        triangulated structure of frame j (and of frame i if it has none) in their codes.
        """
        fi, fj = code_i.data, code_j.data
        p_i, p_j = self.correspondences(fi, fj)
        diag: dict[str, float] = {"n_matches": float(len(p_i))}
        if len(p_i) < self.min_matches:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_MATCHES, diag)
        parallax = float(np.median(np.linalg.norm(p_j - p_i, axis=1)))
        diag["median_flow_px"] = parallax
        if parallax < self.min_parallax_px:
            return self._failed(code_i, code_j, MatchFailure.LOW_PARALLAX, diag)
        try:
            E, mask = cv2.findEssentialMat(
                p_i, p_j, self.K, method=cv2.USAC_MAGSAC, prob=0.999, threshold=self.ransac_px
            )
        except cv2.error:
            E, mask = None, None
        if E is None or mask is None or E.ndim != 2 or E.shape[0] < 3 or E.shape[1] != 3:
            return self._failed(code_i, code_j, MatchFailure.ESSENTIAL_FAILED, diag)
        E = E[:3]  # several solutions come stacked (3k, 3); the first has the most support
        inl = mask.ravel().astype(bool)
        diag["n_essential_inliers"] = float(inl.sum())
        if inl.sum() < self.min_matches:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_INLIERS, diag)
        n_good, R, t, _ = cv2.recoverPose(E, p_i[inl], p_j[inl], self.K)
        diag["n_cheirality"] = float(n_good)
        if n_good < self.min_matches // 2:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_INLIERS, diag)
        t = t.reshape(3) / max(float(np.linalg.norm(t)), 1e-12)
        s, source = 1.0, 0.0
        if self.scale == "triangulated":
            s, source, z_i, z_j, valid = self._relative_scale(code_i, code_j, R, t, p_i[inl], p_j[inl], diag)
        T3 = camera_motion_to_body(R, s * t, self.T_body_cam)
        T = se3_to_se2(T3)
        if self.scale == "unit":
            n2 = float(np.linalg.norm(T[:2, 2]))
            if n2 > 1e-9:
                T[:2, 2] /= n2
        else:
            # Store this pair's structure in the chain's scale (the first pair into a frame wins).
            if not fj.has_structure and valid.sum() >= 8:
                fj.set_structure(p_j[inl][valid], s * z_j[valid])
            if not fi.has_structure and valid.sum() >= 8:
                fi.set_structure(p_i[inl][valid], s * z_i[valid])
            if source > 0:
                self._step_scale = s / max(code_j.k - code_i.k, 1)
        diag.update({"scale": s, "scale_source": source, "yaw_deg": float(np.degrees(se2_xyt(T)[2]))})
        return RelativePose(code_i.k, code_j.k, T, None, float(n_good), True, diag)

    def _relative_scale(self, code_i, code_j, R, t, p_i, p_j, diag):
        """Scale of this pair's unit translation in the chain's units, from frame i's stored structure.

        Returns (scale, source, z_i, z_j, valid): source 1 = shared triangulated points,
        2 = fallback (last scale per step x frame gap), 0 = first pair (unit).
        """
        fi = code_i.data
        z_i, z_j, valid = self._triangulate(R, t, p_i, p_j)
        if fi.has_structure:
            stored = fi.depth_at(p_i, radius=1.5)
            both = valid & np.isfinite(stored) & (stored > 0)
            diag["n_scale_points"] = float(both.sum())
            if both.sum() >= 10:
                ratios = stored[both] / z_i[both]
                return float(np.median(ratios)), 1.0, z_i, z_j, valid
            return self._step_scale * max(code_j.k - code_i.k, 1), 2.0, z_i, z_j, valid
        if not self._started:
            self._started = True
            return 1.0, 0.0, z_i, z_j, valid
        return self._step_scale * max(code_j.k - code_i.k, 1), 2.0, z_i, z_j, valid

    # ------------------------------------------------------------------ figures

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: str | Path) -> Path:
        """Frame j with each match drawn as a flow line from its position in frame i."""
        fi, fj = code_i.data, code_j.data
        p_i, p_j = self.correspondences(fi, fj)
        canvas = cv2.cvtColor(fj.gray, cv2.COLOR_GRAY2BGR)
        for a, b in zip(p_i, p_j, strict=True):
            cv2.line(canvas, (round(a[0]), round(a[1])), (round(b[0]), round(b[1])), (0, 200, 0), 1, cv2.LINE_AA)
            cv2.circle(canvas, (round(b[0]), round(b[1])), 2, (0, 200, 0), -1)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), canvas):
            raise BevfgError(f"{path}: cannot write the match figure")
        return path
