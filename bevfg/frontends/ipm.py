"""``ipm`` and ``ipm-level``: training-free metric BEV front ends (inverse perspective mapping + features).

Each image is warped onto the ground plane of the body frame (z = 0) through the ground
homography given by the intrinsics K and the camera mounting ``T_body_cam`` (height and
pitch; :mod:`bevfg.frontends.ground`), giving a metric bird's-eye image (default 0.05 m per
pixel, x 3..25 m ahead, y ±6 m). Classic features are matched between the two BEV images
(:mod:`bevfg.frontends.bev_features`: GFTT corners tracked with pyramidal Lucas-Kanade, seeded
by a template search, or ORB descriptors), converted to body metres, and a 2-D rigid motion is
fitted by weighted Procrustes inside RANSAC (:mod:`bevfg.frontends.procrustes`: frame-i points
first, the solution ``p_i ≈ T_ij q_j`` directly, no inversion). A camera pitch offset shared by
the two frames is refined jointly with the motion (the forward scale of an IPM is very
sensitive to pitch: 1° at 10 m ahead is ~25 % of the motion). The covariance is the
Gauss-Newton one of the weighted alignment at the solution, ``s² (JᵀWJ)⁻¹`` with the pitch
marginalised, ``s²`` the inlier residual variance factor (floored), plus a sigma floor.

Assumptions: the ground in front of the vehicle is a plane through the body origin (the
body origin lies on the ground below the camera), the camera height and roll are known,
its pitch is known up to the refined offset, and the vehicle's pitch relative to the
road changes little between the two frames.
Things above the ground (cars, walls) are smeared in the BEV and rejected by RANSAC.

``match`` is :meth:`IpmFrontEnd.correspondences` then :meth:`IpmFrontEnd.fit`; a caller that
wants a second fit of the same correspondences (the ground-refined front end's heading) calls
:meth:`IpmFrontEnd.fit_corridor` on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.frontends.bev_features import IpmFrame, detect, match_orb, seed_shift, track_klt
from bevfg.frontends.ground import BevGrid, bev_homography
from bevfg.frontends.ipm_solver import GroundSolver
from bevfg.frontends.procrustes import UNINFORMATIVE_COV
from bevfg.geometry import euler_zyx, se2_inverse, se3
from bevfg.types import Camera, MatchFailure, RelativePose

__all__ = ["Correspondences", "IpmFrame", "IpmFrontEnd", "LevelledIpmFrontEnd"]


@dataclass(frozen=True)
class Correspondences:
    """Matched BEV pixels of a frame pair: ``uv_i``, ``uv_j`` (M, 2) as (u, v), and the matcher's diagnostics."""

    uv_i: np.ndarray
    uv_j: np.ndarray
    diagnostics: dict[str, float]


class IpmFrontEnd(FrontEnd):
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
        s2_floor: lower bound of the residual variance factor (see bevfg.frontends.procrustes.procrustes_covariance).
        seed: RANSAC random seed (mixed with the frame indices, so results do not depend
            on call order).
    """

    name = "ipm"
    description = "inverse perspective mapping + KLT/ORB features + weighted RANSAC Procrustes (training-free)"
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
        self.min_inliers = int(min_inliers)
        self.fit_x_max = None if fit_x_max is None else float(fit_x_max)
        self.refine_pitch = bool(refine_pitch)
        self.pitch0 = np.radians(float(pitch_offset_deg))
        self.cov_floor = np.diag(np.square(np.asarray(cov_floor, dtype=np.float64)))
        self.seed = int(seed)
        self.solver = GroundSolver(
            camera, self.grid, float(sigma_img_px), float(sigma_bev_px), float(thresh_sigma), self.min_inliers,
            self.refine_pitch, self.pitch0, np.radians(float(pitch_sigma_deg)), np.radians(float(max_pitch_deg)),
            float(s2_floor),
        )  # fmt: skip
        self.H_img_ground, self.H_img_bev = self.solver.H_img_ground, self.solver.H_img_bev  # at the prior pitch
        self._visible = self._visible_mask()
        self._mask = cv2.erode(self._visible, np.ones((21, 21), np.uint8))
        self._orb = cv2.ORB_create(nfeatures=self.max_features, fastThreshold=5, edgeThreshold=15, patchSize=15)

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
        orb = self._orb if self.features == "orb" else None
        return FrameCode(int(k), float(t), detect(bev, self._mask, orb, self.max_features))

    # ------------------------------------------------------------------ correspondences

    def correspondences(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> Correspondences:
        """Matched BEV pixels of frames i and j.

        ``prior``: a guess of T_ij (3, 3) that seeds the KLT tracker (each corner starts where
        that motion puts it) instead of the template search; ORB matching ignores it.
        """
        fi, fj = code_i.data, code_j.data
        if self.features == "orb":
            return Correspondences(*match_orb(fi, fj))
        diag = {"n_kpts_i": float(len(fi.kpts))}
        if len(fi.kpts) < 2:
            return Correspondences(np.zeros((0, 2)), np.zeros((0, 2)), diag)
        if prior is None:
            shift, score = seed_shift(fi.bev, fj.bev, self._mask, int(np.ceil(self.max_motion / (2 * self.grid.res))))
            diag["seed_du"], diag["seed_dv"], diag["seed_ncc"] = float(shift[0]), float(shift[1]), score
            guess = (fi.kpts + shift.astype(np.float32)).reshape(-1, 1, 2)
        else:  # frame-i ground points seen from frame j: T_ij⁻¹ p
            p = (
                np.c_[self.grid.to_body(fi.kpts), np.ones(len(fi.kpts))]
                @ se2_inverse(np.asarray(prior, dtype=np.float64)).T
            )
            guess = self.grid.to_px(p[:, :2]).astype(np.float32).reshape(-1, 1, 2)
        uv_i, uv_j = track_klt(fi, fj, guess, self._mask)
        diag["n_tracked"] = float(len(uv_i))
        return Correspondences(uv_i, uv_j, diag)

    # ------------------------------------------------------------------ match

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
        return self.fit(code_i, code_j, self.correspondences(code_i, code_j, prior))

    def fit(self, code_i: FrameCode, code_j: FrameCode, corr: Correspondences) -> RelativePose:
        """``match``'s fit of ``corr``: the matches nearer than ``fit_x_max`` in frame j, else all of them
        (when those give no fit; ``diagnostics["fit_near"]`` says which, with ``fit_x_max``)."""
        diag = dict(corr.diagnostics)
        if self.fit_x_max is not None:
            near = self.grid.to_body(corr.uv_j)[:, 0] < self.fit_x_max
            rel = self._fit_matches(code_i, code_j, corr.uv_i[near], corr.uv_j[near], {**diag, "fit_near": 1.0})
            if rel.ok or near.all():
                return rel
            diag["fit_near"] = 0.0  # too few near matches, or no fit of them: all matches
        return self._fit_matches(code_i, code_j, corr.uv_i, corr.uv_j, diag)

    def fit_corridor(
        self, code_i: FrameCode, code_j: FrameCode, corr: Correspondences, y_half_m: float | None = None
    ) -> RelativePose:
        """The fit of all of ``corr`` whatever ``fit_x_max`` (the whole reach, which resolves the heading:
        a yaw shows as lateral shifts that grow with the distance ahead), or of those within ``y_half_m``
        metres either side in frame j (the road corridor: raised pavements warped as road turn the heading)."""
        uv_i, uv_j = corr.uv_i, corr.uv_j
        if y_half_m is not None:
            inside = np.abs(self.grid.to_body(uv_j)[:, 1]) < float(y_half_m)
            uv_i, uv_j = uv_i[inside], uv_j[inside]
        return self._fit_matches(code_i, code_j, uv_i, uv_j, dict(corr.diagnostics))

    def _rng(self, code_i: FrameCode, code_j: FrameCode) -> np.random.Generator:
        """RANSAC's generator for a pair: the seed mixed with the frame indices (no call-order dependence)."""
        return np.random.default_rng([self.seed, code_i.k & 0xFFFFFFFF, code_j.k & 0xFFFFFFFF])

    def _fit_matches(self, code_i: FrameCode, code_j: FrameCode, uv_i, uv_j, diag: dict) -> RelativePose:
        diag["n_matches"] = float(len(uv_i))
        if len(uv_i) < self.min_inliers:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_MATCHES, diag)
        sol = self.solver.solve(uv_i, uv_j, self._rng(code_i, code_j))
        diag.update(sol.diagnostics)
        diag["inlier_ratio"] = diag.get("n_inliers", 0.0) / max(len(uv_i), 1)
        if sol.fit is None:
            return self._failed(code_i, code_j, sol.failure, diag)
        fit = sol.fit
        return RelativePose(code_i.k, code_j.k, fit.T, sol.cov + self.cov_floor, float(fit.inliers.sum()), True, diag)

    @staticmethod
    def _failed(code_i: FrameCode, code_j: FrameCode, failure: MatchFailure, diag: dict) -> RelativePose:
        return RelativePose(code_i.k, code_j.k, np.eye(3), UNINFORMATIVE_COV.copy(), 0.0, False, diag, failure)

    # ------------------------------------------------------------------ figures

    def plot_matches(self, code_i: FrameCode, code_j: FrameCode, path: str | Path) -> Path:
        """BEV of frame i with each match drawn as a line to its position in frame j's BEV:
        RANSAC inliers green, outliers red."""
        corr = self.correspondences(code_i, code_j)
        inl = np.zeros(len(corr.uv_i), dtype=bool)
        if len(corr.uv_i) >= self.min_inliers:
            sol = self.solver.solve(corr.uv_i, corr.uv_j, self._rng(code_i, code_j))
            if sol.fit is not None:
                inl = sol.fit.inliers
        canvas = cv2.cvtColor(code_i.data.bev, cv2.COLOR_GRAY2BGR)
        for a, b, good in zip(corr.uv_i, corr.uv_j, inl, strict=True):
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
    description = "ipm with each frame warped at the body's pitch and roll from a three-axis gyro"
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
        cam = self.solver.camera_at(self.pitch0)
        T = se3(euler_zyx(roll, pitch, 0.0), np.zeros(3)) @ cam.T_body_cam  # body -> levelled, about the origin
        return bev_homography(Camera(cam.K, T, cam.width, cam.height), self.grid)

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        self.check_attitude(attitude)
        return self._encode(self.warp(np.asarray(image), self.levelled_homography(attitude)), k, t)

    def describe(self) -> dict:
        return {**super().describe(), "attitude": "per frame (pitch, roll)"}
