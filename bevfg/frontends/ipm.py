"""``ipm``: a training-free metric BEV front end (inverse perspective mapping + features).

Each image is warped onto the ground plane of the body frame (z = 0) through the ground
homography given by the intrinsics K and the camera mounting ``T_body_cam`` (height and
pitch), giving a metric bird's-eye image (default 0.05 m per pixel, x 3..25 m ahead,
y ±6 m). Classic features are matched between the two BEV images (GFTT corners tracked
with pyramidal Lucas-Kanade, seeded by a template search, or ORB descriptors), converted
to body metres, and a 2-D rigid motion is fitted by weighted Procrustes inside RANSAC.
A camera pitch offset shared by the two frames is refined jointly with the motion (the
forward scale of an IPM is very sensitive to pitch: 1° at 10 m ahead is ~25 % of the
motion). The covariance is the Gauss-Newton one of the weighted alignment at the
solution, ``s² (JᵀWJ)⁻¹`` with the pitch marginalised, ``s²`` the inlier residual
variance factor (floored), plus a sigma floor.

Assumptions: the ground in front of the vehicle is a plane through the body origin (the
body origin lies on the ground below the camera), the camera height and roll are known,
its pitch is known up to the refined offset, and the vehicle's pitch relative to the
road changes little between the two frames.
Things above the ground (cars, walls) are smeared in the BEV and rejected by RANSAC.

Solver direction (the one documented place): the alignment solves ``p_i ≈ R q_j + t``
for ground points ``q_j`` in body frame j and ``p_i`` in body frame i, which is directly
``T_ij`` (pose of j seen from i); no inversion is needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode
from bevfg.geometry import euler_zyx, pitched, se2, se2_exp, se2_inverse, se2_xyt, se3, se3_inverse, wrap_angle
from bevfg.types import Camera, RelativePose

__all__ = [
    "BevGrid",
    "IpmFrame",
    "IpmFrontEnd",
    "LevelledIpmFrontEnd",
    "Procrustes2D",
    "RansacResult",
    "bev_homography",
    "ground_homography",
    "ground_point_variance",
    "image_to_ground",
    "pitched",
    "procrustes_covariance",
    "ransac_procrustes_2d",
    "refine_forward",
    "weighted_procrustes_2d",
]

#: Covariance returned with ok=False results: effectively "no information" (m², m², rad²).
UNINFORMATIVE_COV = np.diag([1e4, 1e4, 1e2])


# ------------------------------------------------------------------------- BEV geometry


@dataclass(frozen=True)
class BevGrid:
    """A metric BEV raster of the body frame's ground plane.

    Pixel (u, v) (OpenCV convention: integer coordinates at pixel centres, u = column,
    v = row) covers the body point ``x = x_max - (v + 0.5) res``, ``y = y_max - (u + 0.5) res``:
    forward is up, left is left, as seen from above.

    Attributes:
        res: metres per pixel.
        x_min, x_max: forward extent, metres.
        y_min, y_max: lateral extent (left positive), metres.
    """

    res: float = 0.05
    x_min: float = 3.0
    x_max: float = 25.0
    y_min: float = -10.0
    y_max: float = 10.0

    def __post_init__(self):
        if not self.res > 0:
            raise BevfgError(f"BEV resolution must be > 0, got {self.res}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise BevfgError(f"empty BEV extent x {self.x_min}..{self.x_max}, y {self.y_min}..{self.y_max}")
        if self.x_min <= 0:
            raise BevfgError(f"BEV x_min must be > 0 (ahead of the body origin), got {self.x_min}")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the raster."""
        return round((self.x_max - self.x_min) / self.res), round((self.y_max - self.y_min) / self.res)

    @property
    def A_body_px(self) -> np.ndarray:
        """(3, 3) affine map of homogeneous BEV pixels (u, v, 1) to body ground points (x, y, 1)."""
        r = self.res
        return np.array([[0.0, -r, self.x_max - 0.5 * r], [-r, 0.0, self.y_max - 0.5 * r], [0.0, 0.0, 1.0]])

    def to_body(self, px: np.ndarray) -> np.ndarray:
        """BEV pixels (N, 2) as (u, v) -> body ground points (N, 2) as (x, y), metres."""
        px = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        x = self.x_max - (px[:, 1] + 0.5) * self.res
        y = self.y_max - (px[:, 0] + 0.5) * self.res
        return np.stack([x, y], axis=1)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Body ground points (N, 2) as (x, y) metres -> BEV pixels (N, 2) as (u, v)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (self.y_max - xy[:, 1]) / self.res - 0.5
        v = (self.x_max - xy[:, 0]) / self.res - 0.5
        return np.stack([u, v], axis=1)


def ground_homography(camera: Camera) -> np.ndarray:
    """Homography (3, 3) taking body ground points (x, y, 1) (z = 0) to image pixels.

    ``pixel ~ K [r1 r2 t] (x, y, 1)`` with ``[R | t] = T_cam_body`` and r1, r2 its first two
    columns. Raises BevfgError when the camera cannot see the ground plane (singular map).
    """
    T_cam_body = se3_inverse(np.asarray(camera.T_body_cam, dtype=np.float64))
    M = np.column_stack([T_cam_body[:3, 0], T_cam_body[:3, 1], T_cam_body[:3, 3]])
    H = np.asarray(camera.K, dtype=np.float64) @ M
    if abs(np.linalg.det(H)) < 1e-9 * max(1.0, np.abs(H).max() ** 3):
        raise BevfgError("the camera centre lies on the ground plane (z = 0 of the body): no ground homography")
    return H


def bev_homography(camera: Camera, grid: BevGrid) -> np.ndarray:
    """Homography (3, 3) taking BEV pixels (u, v, 1) to image pixels, for ``cv2.WARP_INVERSE_MAP``."""
    return ground_homography(camera) @ grid.A_body_px


def ground_point_variance(H_img_ground: np.ndarray, xy: np.ndarray, sigma_px: float) -> np.ndarray:
    """Isotropic variance (N,) in m² of ground points located with ``sigma_px`` image noise.

    The image-to-ground Jacobian at each point is the inverse of the homography's 2x2
    Jacobian ``(H[:2, :2] - p H[2, :2]) / w`` (p the pixel, w the homogeneous scale); the
    returned variance is ``sigma_px² trace(J Jᵀ) / 2`` (the mean over the two axes), which
    grows as x⁴ / (f h)² along the viewing direction far ahead.

    Args:
        H_img_ground: (3, 3) from :func:`ground_homography`.
        xy: (N, 2) body ground points, metres.
        sigma_px: image-space localisation noise, pixels.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    g = np.column_stack([xy, np.ones(len(xy))])
    h = g @ H_img_ground.T  # (N, 3)
    w = h[:, 2:3]
    p = h[:, :2] / w
    J_img_g = (H_img_ground[None, :2, :2] - p[:, :, None] * H_img_ground[None, 2:3, :2]) / w[:, :, None]  # (N, 2, 2)
    det = J_img_g[:, 0, 0] * J_img_g[:, 1, 1] - J_img_g[:, 0, 1] * J_img_g[:, 1, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    # trace(inv(J) inv(J)^T) = |J|_F^2 / det^2 for 2x2 J.
    frob = np.sum(J_img_g**2, axis=(1, 2))
    return sigma_px**2 * frob / det**2 / 2.0


def image_to_ground(H_img_ground: np.ndarray, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels (N, 2) -> body ground points (N, 2) through the ground homography.

    Returns (xy (N, 2) metres, valid (N,) bool: the pixel's ray meets the ground ahead).
    """
    pix = np.asarray(pix, dtype=np.float64).reshape(-1, 2)
    g = np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(H_img_ground).T
    valid = g[:, 2] > 1e-9
    w = np.where(valid, g[:, 2], 1.0)
    return g[:, :2] / w[:, None], valid


# ------------------------------------------------------------------ weighted Procrustes


@dataclass(frozen=True)
class Procrustes2D:
    """Result of a weighted 2-D rigid alignment ``dst ≈ R src + t``.

    Attributes:
        T: (3, 3) SE(2) matrix [R t; 0 1].
        ok: False for degenerate input (weights ~ 0, fewer than 2 distinct points).
        cost: weighted sum of squared residuals, sum_n w_n |dst_n - R src_n - t|².
    """

    T: np.ndarray
    ok: bool
    cost: float


def weighted_procrustes_2d(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> Procrustes2D:
    """Closed-form minimiser of ``sum_n w_n |dst_n - R src_n - t|²`` over SE(2).

    With weighted centroids s̄, d̄ and centred points, the optimal angle is
    ``atan2(sum w (s × d), sum w (s · d))`` — always a proper rotation (no reflection case
    in 2-D when solving for the angle directly) — and ``t = d̄ - R s̄``. Weights enter once.

    Args:
        src, dst: (N, 2) points.
        w: (N,) non-negative weights (None = ones).
    Returns:
        :class:`Procrustes2D`; degenerate input gives the identity with ok=False (no NaN).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    if src.shape != dst.shape:
        raise ValueError(f"src and dst must have the same shape, got {src.shape} and {dst.shape}")
    w = np.ones(len(src)) if w is None else np.asarray(w, dtype=np.float64).reshape(-1)
    if len(w) != len(src):
        raise ValueError(f"{len(w)} weights for {len(src)} points")
    finite = np.isfinite(w) & np.all(np.isfinite(src), axis=1) & np.all(np.isfinite(dst), axis=1)
    w = np.where(finite & (w > 0), w, 0.0)
    src = np.where(finite[:, None], src, 0.0)
    dst = np.where(finite[:, None], dst, 0.0)
    W = float(w.sum())
    if len(src) < 2 or W <= 1e-12:
        return Procrustes2D(np.eye(3), False, float("inf"))
    s_bar = w @ src / W
    d_bar = w @ dst / W
    sc, dc = src - s_bar, dst - d_bar
    cross = float(np.sum(w * (sc[:, 0] * dc[:, 1] - sc[:, 1] * dc[:, 0])))
    dot = float(np.sum(w * (sc[:, 0] * dc[:, 0] + sc[:, 1] * dc[:, 1])))
    spread = float(np.sum(w * np.sum(sc**2, axis=1)))
    if spread <= 1e-12 * W or np.hypot(cross, dot) <= 1e-15:
        return Procrustes2D(np.eye(3), False, float("inf"))
    theta = np.arctan2(cross, dot)
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s], [s, c]])
    t = d_bar - R @ s_bar
    T = se2(t[0], t[1], theta)
    r = dst - src @ R.T - t
    return Procrustes2D(T, True, float(np.sum(w * np.sum(r**2, axis=1))))


def procrustes_covariance(
    src: np.ndarray,
    dst: np.ndarray,
    w: np.ndarray,
    T: np.ndarray,
    s2_floor: float = 1.0,
) -> tuple[np.ndarray, float, float]:
    """Gauss-Newton covariance (3, 3) of ``T`` in ``dst ≈ T src``, local (x, y, theta) order.

    Residuals ``r_n = dst_n - T exp(ξ) src_n`` have Jacobian ``-R [I₂ | J src_n]`` in the
    right (local, GTSAM) perturbation ξ = (x, y, theta), J the 90° rotation; hence
    ``JᵀWJ = sum_n w_n [[I₂, J src_n], [(J src_n)ᵀ, |src_n|²]]``. With weights ``w_n = 1/σ_n²``
    the variance factor is ``s² = max(sum w r² / (2N - 3), s2_floor)`` and ``Σ = s² (JᵀWJ)⁻¹``.

    Args:
        src, dst: (N, 2) matched points (inliers), N >= 2.
        w: (N,) weights, 1/m².
        T: (3, 3) SE(2) solution.
        s2_floor: lower bound of the variance factor (1 = never more confident than the
            assumed per-point noise).
    Returns:
        (cov (3, 3), s2 (the variance factor used), condition number of JᵀWJ).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    R, t = T[:2, :2], T[:2, 2]
    r = dst - src @ R.T - t
    Jq = np.stack([-src[:, 1], src[:, 0]], axis=1)  # J @ src, (N, 2)
    H = np.zeros((3, 3))
    H[0, 0] = H[1, 1] = w.sum()
    H[:2, 2] = H[2, :2] = w @ Jq
    H[2, 2] = float(w @ np.sum(src**2, axis=1))
    dof = max(2 * len(src) - 3, 1)
    s2 = max(float(np.sum(w * np.sum(r**2, axis=1))) / dof, s2_floor)
    cond = float(np.linalg.cond(H))
    if not np.isfinite(cond) or cond > 1e12:
        return UNINFORMATIVE_COV.copy(), s2, cond
    cov = s2 * np.linalg.inv(H)
    return 0.5 * (cov + cov.T), s2, cond


@dataclass(frozen=True)
class RansacResult:
    """Robust 2-D rigid alignment.

    Attributes:
        T: (3, 3) SE(2), ``dst ≈ T src`` refined on the inliers.
        inliers: (N,) bool.
        ok: False when no hypothesis reached ``min_inliers``.
        iterations: hypotheses drawn.
    """

    T: np.ndarray
    inliers: np.ndarray
    ok: bool
    iterations: int


def ransac_procrustes_2d(
    src: np.ndarray,
    dst: np.ndarray,
    var: np.ndarray,
    *,
    thresh_sigma: float = 3.0,
    max_iters: int = 500,
    confidence: float = 0.999,
    min_inliers: int = 10,
    refine_iters: int = 3,
    rng: np.random.Generator | None = None,
) -> RansacResult:
    """Weighted Procrustes inside RANSAC: ``dst ≈ T src`` with per-match variances.

    Minimal samples of 2 matches; a match is an inlier when its residual is within
    ``thresh_sigma`` of its own standard deviation (``|r_n|² < thresh_sigma² var_n``);
    the best consensus is refined by weighted Procrustes (w = 1/var) and re-scored
    ``refine_iters`` times. The iteration count adapts to the inlier ratio.

    Args:
        src, dst: (N, 2) matched points, metres.
        var: (N,) residual variance of each match, m² (weights are 1/var).
        rng: random generator (default: seeded 0, so results are reproducible).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    var = np.asarray(var, dtype=np.float64).reshape(-1)
    n = len(src)
    none = RansacResult(np.eye(3), np.zeros(n, dtype=bool), False, 0)
    if n < max(2, min_inliers):
        return none
    rng = np.random.default_rng(0) if rng is None else rng
    w = 1.0 / var
    thr2 = thresh_sigma**2 * var

    def score(T):
        r = dst - src @ T[:2, :2].T - T[:2, 2]
        d2 = np.sum(r**2, axis=1)
        inl = d2 < thr2
        # MSAC-style truncated cost: ties between equal inlier counts go to the tighter fit.
        return inl, float(np.sum(np.minimum(d2, thr2) * w))

    best_inl, best_cost, iters, needed = None, np.inf, 0, max_iters
    while iters < min(needed, max_iters):
        iters += 1
        a, b = rng.choice(n, size=2, replace=False)
        if np.sum((src[a] - src[b]) ** 2) < 1e-4:
            continue
        fit = weighted_procrustes_2d(src[[a, b]], dst[[a, b]])
        if not fit.ok:
            continue
        inl, cost = score(fit.T)
        if cost < best_cost:
            best_inl, best_cost = inl, cost
            ratio = max(inl.mean(), 1e-3)
            needed = int(np.ceil(np.log(1 - confidence) / np.log(max(1 - ratio**2, 1e-12))))
    if best_inl is None or best_inl.sum() < min_inliers:
        return RansacResult(np.eye(3), np.zeros(n, dtype=bool) if best_inl is None else best_inl, False, iters)
    inl, T = best_inl, np.eye(3)
    for _ in range(max(refine_iters, 1)):
        fit = weighted_procrustes_2d(src[inl], dst[inl], w[inl])
        if not fit.ok:
            return RansacResult(np.eye(3), inl, False, iters)
        T = fit.T
        new_inl, _ = score(T)
        if new_inl.sum() < min_inliers:
            break
        if np.array_equal(new_inl, inl):
            break
        inl = new_inl
    return RansacResult(T, inl, bool(inl.sum() >= min_inliers), iters)


# ------------------------------------------------------------------------- front end


@dataclass(frozen=True)
class IpmFrame:
    """What :class:`IpmFrontEnd` keeps of one frame.

    Attributes:
        bev: (rows, cols) uint8 grayscale BEV image.
        kpts: (N, 2) float32 BEV pixel coordinates (u, v) of detected features.
        desc: (N, 32) uint8 ORB descriptors, or None for the KLT matcher.
    """

    bev: np.ndarray
    kpts: np.ndarray
    desc: np.ndarray | None


@dataclass(frozen=True)
class _Fit:
    T: np.ndarray  # (3, 3) T_ij
    delta: float  # pitch offset, rad
    inliers: np.ndarray  # (M,) bool over the matches
    cost: float  # whitened cost on the inliers (with the pitch prior)


class IpmFrontEnd:
    """Inverse perspective mapping + classic features + weighted RANSAC Procrustes.

    Args:
        camera: camera of the native images given to :meth:`encode`.
        res: BEV metres per pixel.
        x_range, y_range: BEV extent in body metres (forward, left). The default ±6 m keeps
            to the road corridor: verges, kerbs and pavements off the road plane biased
            pitch and yaw on KITTI with ±10 m (docs/baselines.md).
        features: ``"klt"`` (GFTT corners of frame i tracked into frame j by pyramidal
            Lucas-Kanade, seeded by a template search of the road ahead) or ``"orb"`` (ORB
            descriptors, mutual nearest neighbours with a ratio test).
        max_features: corners/keypoints per BEV image.
        max_motion: largest expected motion between two matched frames, metres (KLT seed
            search range).
        sigma_img_px: image-space localisation noise of a feature, pixels (weights).
        sigma_bev_px: BEV-space localisation noise of a feature, BEV pixels (weights).
        thresh_sigma: RANSAC inlier threshold in standard deviations of each match.
        min_inliers: fewer inliers than this gives ok=False.
        fit_x_max: matches whose ground point lies further ahead than this in frame j (the
            later frame, where it is nearer), metres, are dropped before the fit (None: all).
            Far ground resolves forward motion poorly (its image footprint grows as x²) and its
            matches err beyond their noise model; bounding frame j's distance rather than the BEV's
            reach keeps long steps' matches (their frame-i points lie further out). When the
            near matches give no fit, all are fitted (``diagnostics["fit_near"]`` 0).
        refine_pitch: estimate, per pair, a camera pitch offset shared by both frames
            jointly with T_ij (see :meth:`match`); False uses T_body_cam as given.
        pitch_offset_deg: pitch offset added to T_body_cam (positive = looking further
            down); the prior mean of the refinement.
        pitch_sigma_deg: prior standard deviation of the refined offset; ``max_pitch_deg``
            bounds it.
        cov_floor: sigmas (m, m, rad) added in quadrature to every covariance.
        s2_floor: lower bound of the residual variance factor (see procrustes_covariance).
        seed: RANSAC random seed (mixed with the frame indices, so results do not depend
            on call order).
    """

    name = "ipm"
    metric_scale = True
    has_covariance = True

    def __init__(
        self,
        camera: Camera,
        res: float = 0.05,
        x_range: tuple[float, float] = (3.0, 25.0),
        y_range: tuple[float, float] = (-6.0, 6.0),
        features: str = "klt",
        max_features: int = 1500,
        max_motion: float = 5.0,
        sigma_img_px: float = 1.0,
        sigma_bev_px: float = 0.7,
        thresh_sigma: float = 3.0,
        min_inliers: int = 12,
        fit_x_max: float | None = None,
        refine_pitch: bool = True,
        pitch_offset_deg: float = 0.0,
        pitch_sigma_deg: float = 2.0,
        max_pitch_deg: float = 5.0,
        cov_floor: tuple[float, float, float] = (0.01, 0.01, 0.001),
        s2_floor: float = 1.0,
        seed: int = 0,
    ):
        if features not in ("klt", "orb"):
            raise BevfgError(f"ipm: unknown features {features!r} (klt or orb)")
        self.camera = camera
        self.grid = BevGrid(float(res), float(x_range[0]), float(x_range[1]), float(y_range[0]), float(y_range[1]))
        self.features = features
        self.max_features = int(max_features)
        self.max_motion = float(max_motion)
        self.sigma_img_px = float(sigma_img_px)
        self.sigma_bev_px = float(sigma_bev_px)
        self.thresh_sigma = float(thresh_sigma)
        self.min_inliers = int(min_inliers)
        self.fit_x_max = None if fit_x_max is None else float(fit_x_max)
        self.refine_pitch = bool(refine_pitch)
        self.pitch0 = np.radians(float(pitch_offset_deg))
        self.pitch_sigma = np.radians(float(pitch_sigma_deg))
        self.max_pitch = np.radians(float(max_pitch_deg))
        self.cov_floor = np.diag(np.square(np.asarray(cov_floor, dtype=np.float64)))
        self.s2_floor = float(s2_floor)
        self.seed = int(seed)
        # The BEV is warped with the prior pitch; refinement works on the image pixels.
        self.H_img_ground = ground_homography(self._camera_at(self.pitch0))
        self.H_img_bev = self.H_img_ground @ self.grid.A_body_px
        self._visible = self._visible_mask()
        self._mask = cv2.erode(self._visible, np.ones((21, 21), np.uint8))
        self._orb = cv2.ORB_create(nfeatures=self.max_features, fastThreshold=5, edgeThreshold=15, patchSize=15)

    def _camera_at(self, delta: float) -> Camera:
        T = pitched(self.camera.T_body_cam, delta)
        return Camera(np.asarray(self.camera.K, dtype=np.float64), T, self.camera.width, self.camera.height)

    def describe(self) -> dict:
        g = self.grid
        return {
            "name": self.name,
            "features": self.features,
            "bev": f"{g.shape[1]}x{g.shape[0]} px at {g.res:g} m, x {g.x_min:g}..{g.x_max:g} m, "
            f"y {g.y_min:g}..{g.y_max:g} m",
            "refine_pitch": self.refine_pitch,
            "fit_x_max_m": self.fit_x_max,
            "visible_fraction": float(np.mean(self._visible > 0)),
        }

    # ------------------------------------------------------------------ encode

    def _visible_mask(self) -> np.ndarray:
        """(rows, cols) uint8, 255 where the BEV pixel's ground point projects inside the image."""
        rows, cols = self.grid.shape
        u, v = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
        h = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1) @ self.H_img_bev.T
        z = h[:, 2]
        safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
        px, py = h[:, 0] / safe, h[:, 1] / safe
        W, Hh = self.camera.width, self.camera.height
        inside = (z > 0) & (px >= 1) & (px <= W - 2) & (py >= 1) & (py <= Hh - 2)
        return inside.reshape(rows, cols).astype(np.uint8) * 255

    def warp(self, image: np.ndarray, H_img_bev: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8 RGB or (H, W) gray image -> (rows, cols) uint8 BEV image.

        Pixels the camera does not see are filled with the mean of the visible ones, so
        that the border of the visible region is not an edge that moves with the camera.
        ``H_img_bev``: the frame's own BEV-to-image homography (default: the mounted camera's).
        """
        if image.ndim == 3 and image.shape[2] == 3:
            gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        elif image.ndim == 2:
            gray = image
        else:
            raise BevfgError(f"ipm: expected an (H, W, 3) RGB image, got shape {image.shape}")
        if (gray.shape[1], gray.shape[0]) != (self.camera.width, self.camera.height):
            raise BevfgError(
                f"ipm: image is {gray.shape[1]}x{gray.shape[0]}, the camera is {self.camera.width}x{self.camera.height}"
            )
        rows, cols = self.grid.shape
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        H = self.H_img_bev if H_img_bev is None else H_img_bev
        bev = cv2.warpPerspective(gray, H, (cols, rows), flags=flags, borderMode=cv2.BORDER_REPLICATE)
        seen = self._visible > 0
        if seen.any():
            bev[~seen] = np.uint8(np.mean(bev[seen]))
        return bev

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        if attitude is not None:
            raise BevfgError(f"{self.name}: warps at the mounted camera's pitch; use ipm-level to give an attitude")
        return self._encode(self.warp(np.asarray(image)), k, t)

    def _encode(self, bev: np.ndarray, k: int, t: float) -> FrameCode:
        desc = None
        if self.features == "orb":
            kps, desc = self._orb.detectAndCompute(bev, self._mask)
            kpts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
            if desc is None:
                desc = np.zeros((0, 32), np.uint8)
        else:
            c = cv2.goodFeaturesToTrack(bev, self.max_features, 0.005, 5, mask=self._mask, blockSize=7)
            kpts = np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2).astype(np.float32)
        return FrameCode(int(k), float(t), IpmFrame(bev, kpts, desc))

    # ------------------------------------------------------------------ correspondences

    def correspondences(
        self, fi: IpmFrame, fj: IpmFrame, prior: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """Matched BEV pixels (M, 2) as (u, v) in frame i and in frame j, with diagnostics.

        ``prior``: a guess of T_ij (3, 3) that seeds the KLT tracker (each corner starts where
        that motion puts it) instead of the template search; ORB matching ignores it.
        """
        if self.features == "orb":
            return self._match_orb(fi, fj)
        return self._track_klt(fi, fj, prior)

    def _match_orb(self, fi: IpmFrame, fj: IpmFrame):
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

    def _seed_shift(self, fi: IpmFrame, fj: IpmFrame) -> tuple[np.ndarray, float]:
        """Shift (du, dv) BEV pixels of frame i's content in frame j, and its NCC score.

        Template search (normalised cross-correlation, at half resolution) of a band of
        frame i's visible rows in frame j, over ±max_motion.
        """
        half_i, half_j = cv2.pyrDown(fi.bev), cv2.pyrDown(fj.bev)
        vis = cv2.pyrDown(self._mask) > 0
        m = int(np.ceil(self.max_motion / (2 * self.grid.res)))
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

    def _track_klt(self, fi: IpmFrame, fj: IpmFrame, prior: np.ndarray | None = None):
        diag = {"n_kpts_i": float(len(fi.kpts))}
        if len(fi.kpts) < 2:
            return np.zeros((0, 2)), np.zeros((0, 2)), diag
        p0 = fi.kpts.reshape(-1, 1, 2)
        if prior is None:
            shift, score = self._seed_shift(fi, fj)
            diag["seed_du"], diag["seed_dv"], diag["seed_ncc"] = float(shift[0]), float(shift[1]), score
            guess = (fi.kpts + shift.astype(np.float32)).reshape(-1, 1, 2)
        else:  # frame-i ground points seen from frame j: T_ij⁻¹ p
            p = (
                np.c_[self.grid.to_body(fi.kpts), np.ones(len(fi.kpts))]
                @ se2_inverse(np.asarray(prior, dtype=np.float64)).T
            )
            guess = self.grid.to_px(p[:, :2]).astype(np.float32).reshape(-1, 1, 2)
        term = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        lk = {"winSize": (21, 21), "maxLevel": 2, "criteria": term}
        use = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st, _ = cv2.calcOpticalFlowPyrLK(fi.bev, fj.bev, p0, guess.copy(), flags=use, **lk)
        p1b, st_b, _ = cv2.calcOpticalFlowPyrLK(fj.bev, fi.bev, p1, p0.copy(), flags=use, **lk)
        p0, p1, p1b = p0.reshape(-1, 2), p1.reshape(-1, 2), p1b.reshape(-1, 2)
        good = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(p1b - p0, axis=1) < 1.0)
        rows, cols = self._mask.shape
        ui, vi = np.round(p1[:, 0]).astype(int), np.round(p1[:, 1]).astype(int)
        good &= (ui >= 0) & (ui < cols) & (vi >= 0) & (vi < rows)
        good[good] &= self._mask[vi[good], ui[good]] > 0
        diag["n_tracked"] = float(good.sum())
        return p0[good].astype(np.float64), p1[good].astype(np.float64), diag

    # ------------------------------------------------------------------ solve

    def _ground(self, pix: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
        """Image pixels (N, 2) -> ground points (N, 2) for pitch offset ``delta`` (absolute), valid mask."""
        return image_to_ground(ground_homography(self._camera_at(delta)), pix)

    def _fit(self, pix_i, pix_j, var, inliers, delta0) -> _Fit:
        """Weighted Procrustes on ``inliers``, jointly with the pitch offset when refining."""
        w = 1.0 / var

        def solve(delta):
            p, vp = self._ground(pix_i, delta)
            q, vq = self._ground(pix_j, delta)
            sel = inliers & vp & vq
            fit = weighted_procrustes_2d(q[sel], p[sel], w[sel])
            prior = ((delta - self.pitch0) / self.pitch_sigma) ** 2 if self.refine_pitch else 0.0
            return fit, fit.cost + prior

        if self.refine_pitch:
            from scipy.optimize import minimize_scalar

            lo, hi = self.pitch0 - self.max_pitch, self.pitch0 + self.max_pitch
            opt = minimize_scalar(lambda d: solve(d)[1], bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
            delta = float(opt.x)
        else:
            delta = float(delta0)
        fit, cost = solve(delta)
        return _Fit(fit.T if fit.ok else np.eye(3), delta, inliers, cost if fit.ok else float("inf"))

    def _classify(self, pix_i, pix_j, var, T, delta) -> np.ndarray:
        p, vp = self._ground(pix_i, delta)
        q, vq = self._ground(pix_j, delta)
        r = p - q @ T[:2, :2].T - T[:2, 2]
        return vp & vq & (np.sum(r**2, axis=1) < self.thresh_sigma**2 * var)

    def _covariance(self, pix_i, pix_j, var, fit: _Fit) -> tuple[np.ndarray, float, float]:
        """Gauss-Newton covariance of T_ij (3, 3), marginalising the pitch offset when refined."""
        sel = fit.inliers
        if not self.refine_pitch:
            p, _ = self._ground(pix_i[sel], fit.delta)
            q, _ = self._ground(pix_j[sel], fit.delta)
            return procrustes_covariance(q, p, 1.0 / var[sel], fit.T, self.s2_floor)
        sw = 1.0 / np.sqrt(var[sel])

        def resid(x):  # (2N,) whitened residuals at T exp(xi), pitch delta + d
            p, _ = self._ground(pix_i[sel], fit.delta + x[3])
            q, _ = self._ground(pix_j[sel], fit.delta + x[3])
            T = fit.T @ se2_exp(x[:3])
            return ((p - q @ T[:2, :2].T - T[:2, 2]) * sw[:, None]).ravel()

        r0 = resid(np.zeros(4))
        eps = np.array([1e-5, 1e-5, 1e-6, 1e-6])
        J = np.empty((len(r0), 4))
        for a in range(4):
            e = np.zeros(4)
            e[a] = eps[a]
            J[:, a] = (resid(e) - resid(-e)) / (2 * eps[a])
        H = J.T @ J
        H[3, 3] += 1.0 / self.pitch_sigma**2
        dof = max(len(r0) - 4, 1)
        s2 = max(float(r0 @ r0) / dof, self.s2_floor)
        cond = float(np.linalg.cond(H))
        if not np.isfinite(cond) or cond > 1e14:
            return UNINFORMATIVE_COV.copy(), s2, cond
        cov = s2 * np.linalg.inv(H)[:3, :3]
        return 0.5 * (cov + cov.T), s2, cond

    def _failed(self, code_i: FrameCode, code_j: FrameCode, reason: str, diag: dict) -> RelativePose:
        codes = {"too_few_matches": 1.0, "too_few_inliers": 2.0, "degenerate": 3.0}
        diag = {**diag, "fail_code": codes[reason]}
        return RelativePose(code_i.k, code_j.k, np.eye(3), UNINFORMATIVE_COV.copy(), 0.0, False, diag)

    def solve(self, uv_i: np.ndarray, uv_j: np.ndarray, rng: np.random.Generator) -> tuple[_Fit | None, dict]:
        """Robust T_ij from matched BEV pixels of frames i and j (M, 2): RANSAC on the prior
        geometry, then alternating pitch refinement and inlier re-classification."""
        diag: dict[str, float] = {}
        pix_i = transform_h(self.H_img_bev, uv_i)
        pix_j = transform_h(self.H_img_bev, uv_j)
        p_i, q_j = self.grid.to_body(uv_i), self.grid.to_body(uv_j)
        var = (
            2 * (self.sigma_bev_px * self.grid.res) ** 2
            + ground_point_variance(self.H_img_ground, p_i, self.sigma_img_px)
            + ground_point_variance(self.H_img_ground, q_j, self.sigma_img_px)
        )
        # Solve p_i ≈ T q_j: src = frame-j points, dst = frame-i points, so T = T_ij.
        # The first pass tolerates the prior pitch's distortion with a wider threshold.
        wide = 2.0 if self.refine_pitch else 1.0
        rs = ransac_procrustes_2d(
            q_j, p_i, var, thresh_sigma=wide * self.thresh_sigma, min_inliers=self.min_inliers, rng=rng
        )
        diag["ransac_iters"] = float(rs.iterations)
        if not rs.ok:
            diag["n_inliers"] = float(rs.inliers.sum())
            return None, diag
        fit = _Fit(rs.T, self.pitch0, rs.inliers, float("inf"))
        for _ in range(3 if self.refine_pitch else 1):
            fit = self._fit(pix_i, pix_j, var, fit.inliers, fit.delta)
            inl = self._classify(pix_i, pix_j, var, fit.T, fit.delta)
            if inl.sum() < self.min_inliers:
                break
            if np.array_equal(inl, fit.inliers):
                break
            fit = _Fit(fit.T, fit.delta, inl, fit.cost)
        else:
            fit = self._fit(pix_i, pix_j, var, fit.inliers, fit.delta)
        diag["n_inliers"] = float(fit.inliers.sum())
        diag["pitch_offset_deg"] = float(np.degrees(fit.delta))
        if fit.inliers.sum() < self.min_inliers or not np.isfinite(fit.cost):
            return None, diag
        cov, s2, cond = self._covariance(pix_i, pix_j, var, fit)
        diag.update({"s2": s2, "hessian_cond": cond})
        if cond > 1e14:
            return None, {**diag, "degenerate": 1.0}
        return _Fit(fit.T, fit.delta, fit.inliers, fit.cost), {**diag, "_cov": cov}

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """T_ij (pose of frame j seen from frame i) with covariance; never raises on image content.

        Steps: (1) features of frame i found in frame j (KLT or ORB), in BEV pixels; the KLT
        tracker starts each corner where ``prior`` (a guess of T_ij, e.g. another front end's)
        puts it, or, without one, at the template search's shift;
        (2) weighted Procrustes in RANSAC (minimal sample 2) on the ground points of the
        prior geometry, a match's weight 1/σ² from its BEV and image localisation noise;
        (3) with ``refine_pitch``: a camera pitch offset δ shared by both frames is found by
        a bounded 1-D search (each δ re-projects the image pixels of the inliers onto the
        ground and solves the Procrustes in closed form, plus a Gaussian prior on δ), then
        the inliers are re-classified, up to three rounds; (4) covariance s² (JᵀWJ)⁻¹ of
        (x, y, θ) with δ marginalised, plus ``cov_floor``.
        """
        return self._match_or_all(code_i, code_j, *self.correspondences(code_i.data, code_j.data, prior))

    def match_fits(
        self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None, whole_y_max: float | None = None
    ) -> tuple[RelativePose, RelativePose]:
        """``match``'s result and the fit of all matches (whatever ``fit_x_max``), from one tracking.

        The near ground resolves forward motion best, the whole reach the heading (a yaw shows as
        lateral shifts that grow with the distance ahead). ``whole_y_max``: the whole fit takes only
        the matches within this many metres either side in frame j (the road corridor: raised
        pavements warped as road turn the heading). A fit that is already the one asked for is
        not repeated.
        """
        uv_i, uv_j, diag = self.correspondences(code_i.data, code_j.data, prior)
        rel = self._match_or_all(code_i, code_j, uv_i, uv_j, dict(diag))
        if whole_y_max is not None:
            inside = np.abs(self.grid.to_body(uv_j)[:, 1]) < float(whole_y_max)
            return rel, self._match_fit(code_i, code_j, uv_i[inside], uv_j[inside], diag)
        if self.fit_x_max is None or rel.diagnostics.get("fit_near") == 0.0:
            return rel, rel  # match fitted all matches
        return rel, self._match_fit(code_i, code_j, uv_i, uv_j, diag)

    def _match_or_all(self, code_i: FrameCode, code_j: FrameCode, uv_i, uv_j, diag: dict) -> RelativePose:
        """``match``'s fit of correspondences: the near ones (``fit_x_max``), else all."""
        if self.fit_x_max is not None:
            near = self.grid.to_body(uv_j)[:, 0] < self.fit_x_max
            rel = self._match_fit(code_i, code_j, uv_i[near], uv_j[near], {**diag, "fit_near": 1.0})
            if rel.ok or near.all():
                return rel
            diag["fit_near"] = 0.0  # too few near matches, or no fit of them: all matches
        return self._match_fit(code_i, code_j, uv_i, uv_j, diag)

    def _match_fit(self, code_i: FrameCode, code_j: FrameCode, uv_i, uv_j, diag: dict) -> RelativePose:
        diag["n_matches"] = float(len(uv_i))
        if len(uv_i) < self.min_inliers:
            return self._failed(code_i, code_j, "too_few_matches", diag)
        rng = np.random.default_rng([self.seed, code_i.k & 0xFFFFFFFF, code_j.k & 0xFFFFFFFF])
        fit, d = self.solve(uv_i, uv_j, rng)
        cov = d.pop("_cov", None)
        diag.update(d)
        diag["inlier_ratio"] = diag.get("n_inliers", 0.0) / max(len(uv_i), 1)
        if fit is None:
            return self._failed(code_i, code_j, "degenerate" if "degenerate" in d else "too_few_inliers", diag)
        return RelativePose(code_i.k, code_j.k, fit.T, cov + self.cov_floor, float(fit.inliers.sum()), True, diag)

    # ------------------------------------------------------------------ figures

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: str | Path) -> Path:
        """BEV of frame i with each match drawn as a line to its position in frame j's BEV:
        RANSAC inliers green, outliers red."""
        fi, fj = code_i.data, code_j.data
        uv_i, uv_j, _ = self.correspondences(fi, fj)
        inl = np.zeros(len(uv_i), dtype=bool)
        if len(uv_i) >= self.min_inliers:
            rng = np.random.default_rng([self.seed, code_i.k & 0xFFFFFFFF, code_j.k & 0xFFFFFFFF])
            fit, _ = self.solve(uv_i, uv_j, rng)
            if fit is not None:
                inl = fit.inliers
        canvas = cv2.cvtColor(fi.bev, cv2.COLOR_GRAY2BGR)
        for a, b, good in zip(uv_i, uv_j, inl, strict=True):
            colour = (0, 200, 0) if good else (0, 0, 230)
            pa, pb = (round(a[0]), round(a[1])), (round(b[0]), round(b[1]))
            cv2.line(canvas, pa, pb, colour, 1, cv2.LINE_AA)
            cv2.circle(canvas, pa, 2, colour, -1)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), canvas):
            raise BevfgError(f"{path}: cannot write the match figure")
        return path


class LevelledIpmFrontEnd(IpmFrontEnd):
    """``ipm`` with each frame warped at the body's own pitch and roll (``ipm-level``).

    ``encode(image, k, t, attitude=(pitch, roll))`` (radians; the pipeline integrates them
    from a three-axis gyro, as for the levelled network) warps the image onto the ground of
    the levelled body frame: the camera mounted as ``T_body_cam`` (plus ``pitch_offset_deg``)
    and rotated by ``R = Ry(pitch) Rx(roll)``, the body-to-levelled rotation about the body
    origin on the ground. The body's pitch between two frames — what breaks ``ipm`` on a
    vibrating vehicle (the simulator pitches its body by 0.25 deg of vibration and 0.35 deg per
    m/s² of acceleration) — then no longer distorts one BEV against the other, so no pitch is
    refined (``refine_pitch`` must stay False). Other options as :class:`IpmFrontEnd`.
    """

    name = "ipm-level"
    needs_attitude = True

    def __init__(self, camera: Camera, refine_pitch: bool = False, **options):
        if refine_pitch:
            raise BevfgError("ipm-level: the attitude replaces the pitch refinement (refine_pitch must be false)")
        super().__init__(camera, refine_pitch=False, **options)

    def levelled_homography(self, attitude) -> np.ndarray:
        """BEV-to-image homography (3, 3) of a frame at body (pitch, roll), radians."""
        pitch, roll = (float(a) for a in np.asarray(attitude, dtype=np.float64).reshape(2))
        if not (np.isfinite(pitch) and np.isfinite(roll)):
            raise BevfgError(f"ipm-level: attitude must be finite (pitch, roll), got {attitude!r}")
        cam = self._camera_at(self.pitch0)
        T = se3(euler_zyx(roll, pitch, 0.0), np.zeros(3)) @ cam.T_body_cam  # body -> levelled, about the origin
        return ground_homography(Camera(cam.K, T, cam.width, cam.height)) @ self.grid.A_body_px

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        if attitude is None:
            raise BevfgError("ipm-level: encode needs attitude=(pitch, roll), radians (the body's, from a gyro)")
        return self._encode(self.warp(np.asarray(image), self.levelled_homography(attitude)), k, t)

    def describe(self) -> dict:
        return {**super().describe(), "attitude": "per frame (pitch, roll)"}


def refine_forward(
    T_net: np.ndarray, ground: RelativePose, gate_m: float, reference: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """A step T_ij (3, 3) with its forward translation taken from a ground-resolution match.

    ``ground`` (an ``ipm-level`` match seeded with ``T_net``, or with ``reference``) replaces
    the forward (x) translation of ``T_net`` when it is ok and its translation lies within
    ``gate_m`` metres of ``reference``'s (default ``T_net``'s); the lateral translation and the
    yaw stay ``T_net``'s. Returns the step and whether it was refined.
    """
    T_net = np.asarray(T_net, dtype=np.float64)
    if not _within_gate(ground, T_net if reference is None else reference, gate_m):
        return T_net.copy(), False
    T = T_net.copy()
    T[0, 2] = ground.T_ij[0, 2]
    return T, True


def blend_yaw(
    T: np.ndarray, ground: RelativePose, weight: float, gate_m: float, reference: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """A step T_ij (3, 3) with its yaw moved ``weight`` of the way to a ground match's.

    ``ground`` (an ``ipm-level`` match of the whole reach, seeded with ``reference``, default
    ``T``) counts when it is ok and its translation lies within ``gate_m`` metres of
    ``reference``'s; the translation stays ``T``'s. ``weight`` 0 keeps ``T``'s yaw, 1 takes the
    tracker's. Returns the step and whether the yaw was blended.
    """
    T = np.asarray(T, dtype=np.float64)
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"yaw weight must be in [0, 1], got {weight}")
    if weight == 0.0 or not _within_gate(ground, T if reference is None else reference, gate_m):
        return T.copy(), False
    x, y, th = se2_xyt(T)
    d = se2_xyt(ground.T_ij)[2] - th
    return se2(x, y, th + weight * float(wrap_angle(d))), True  # along the shorter arc


def _within_gate(ground: RelativePose, reference: np.ndarray, gate_m: float) -> bool:
    """Whether a ground match counts: ok, its translation within ``gate_m`` metres of ``reference`` (3, 3)'s."""
    ref = np.asarray(reference, dtype=np.float64)
    return bool(ground.ok and np.linalg.norm(ground.T_ij[:2, 2] - ref[:2, 2]) < gate_m)


def transform_h(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a homography (3, 3) to points (N, 2) -> (N, 2)."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    h = np.column_stack([pts, np.ones(len(pts))]) @ np.asarray(H, dtype=np.float64).T
    return h[:, :2] / h[:, 2:3]
