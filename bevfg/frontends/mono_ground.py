"""``mono-ground``: training-free metric monocular odometry — epipolar motion, scale from the road.

For a frame pair (i, j):

1. **Tracks.** GFTT corners of frame i (a share of them detected inside the road corridor, where
   texture is weak, with a lower quality level) are tracked into frame j by pyramidal
   Lucas-Kanade with a forward-backward check (≤ 1 px), once per frame: the consecutive pair
   carries the earlier tracks on, and the skip edges read their correspondences from frame j's
   track table (:meth:`MonoGroundFrontEnd.correspondences`).
2. **Rotation and translation direction** from the five-point essential matrix in MAGSAC++ and
   ``cv2.recoverPose``'s cheirality test (:func:`bevfg.frontends.two_view.essential_motion`).
3. **Metric scale from the road.** The tracks whose frame-i pixel lies in the lane (the calibrated
   ground plane seen between ``x_range`` ahead along the path — cut where a pixel spans more than
   ``max_footprint_m`` of road — and ``lane_m`` either side, from ``T_body_cam``: camera height and
   pitch; the path is bent by the pair's own curvature, its yaw over the distance predicted from the
   speed, so that in a turn the lane follows the road) are fitted with the plane-induced homography of the motion
   (:func:`bevfg.frontends.plane_scale.fit_road_motion`: RANSAC, then R, t and the plane refined
   together in pixels, the plane's tilt free within ``max_tilt_deg`` of the calibration with a
   Gaussian prior centred on the road normal tracked so far); scale = the camera's height over
   that plane, in units of the pair's baseline. Cars, kerbs and walls do not follow the road's
   homography and fall out as outliers; a road that tilts is the free normal. The road is then
   tracked again in frame j warped by that homography (a road patch ahead expands, and plain
   KLT tracks of it lag) and refitted (:meth:`MonoGroundFrontEnd._retracked_fit`).
4. **Scale that does not jump.** A constant-speed Kalman filter runs over the consecutive pairs'
   road scales. A scale inconsistent (beyond ``gate_sigma`` standard deviations)
   with the one predicted from the last accepted speed — whose uncertainty grows with
   ``max_accel`` over the time since — is replaced by that prediction, as is a scale the road
   could not give (too few road inliers); the edge then carries the prediction's wider
   covariance (``diagnostics["scale_source"]``: 1 road, 2 predicted). The speed is updated only
   from road scales of consecutive edges; a skip edge takes the prediction without a road fit
   when the consecutive pair of its frame j has just measured the speed (``road_on_skips``).
5. **SE(2).** ``X_j = R X_i + s t`` is conjugated into the body frame and projected onto the
   ground (:func:`bevfg.frontends.two_view.body_motion`); a road-scaled pair takes R and t from
   the road fit for the translation and its heading change from the essential matrix. The covariance propagates the
   Gauss-Newton covariance of the epipolar fit (rotation and direction, from the Sampson
   distances) and of the scale (from the homography fit) to (x, y, θ), plus ``cov_floor``.

A pair that cannot be solved — too few tracks, an image that did not move (median flow below
``min_parallax_px``), no essential matrix, too few inliers, or no road scale and no speed to
predict from — has ``ok`` False, ``failure`` set and an uninformative covariance; it is never
given a made-up pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bevfg.errors import BevfgError
from bevfg.frontends import FrameCode, FrontEnd
from bevfg.frontends.images import gray_uint8
from bevfg.frontends.lane import ground_points, in_lane, road_mask
from bevfg.frontends.plane_scale import fit_road_motion, ground_normal
from bevfg.frontends.procrustes import UNINFORMATIVE_COV
from bevfg.frontends.tracks import Tracks, klt, klt_mask, near
from bevfg.frontends.two_view import body_covariance, body_motion, essential_motion, motion_covariance
from bevfg.geometry import se2, se2_xyt
from bevfg.types import Camera, MatchFailure, RelativePose

__all__ = ["MonoGroundFrontEnd"]


@dataclass
class _Frame:
    """A frame's payload: the (H, W) grey image, its GFTT corners (N, 2) float32, the (H, W) uint8 road
    corridor they were detected in and, once the frame has been matched with the one before it, the
    tracks that reached it."""

    gray: np.ndarray
    corners: np.ndarray
    road: np.ndarray
    tracks: Tracks | None = None


def _on_road(road: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,) bool: pixels (N, 2) inside the (H, W) road corridor mask."""
    px = np.round(p).astype(int)
    return road[px[:, 1], px[:, 0]] > 0


def _tilt(n: np.ndarray, n0: np.ndarray) -> float:
    """Angle between two unit normals, degrees."""
    return float(np.degrees(np.arccos(np.clip(float(n @ n0), -1.0, 1.0))))


class MonoGroundFrontEnd(FrontEnd):
    """Essential-matrix motion of a monocular camera with its metric scale from the road plane.

    Args:
        camera: camera of the native images given to :meth:`encode` (intrinsics and ``T_body_cam``:
            the camera's height over the ground and its pitch and roll).
        max_features: GFTT corners per image outside the road corridor (600: the KITTI 07 snippet's consecutive
            steps came out 1.3 % longer — nearer the truth — than with 1200, and each frame tracks fewer points).
        road_features: corners per image inside it (quality level ``road_quality``).
        x_range: the corridor's extent ahead of the body origin, metres.
        max_footprint_m: the corridor also ends where one pixel spans more than this along the road
            (``x² / (f h)``, metres): beyond, the road's texture is not resolved and its tracks are biased.
        corridor_m: its half-width, metres (kerbs and pavements beyond it are off the road plane).
        ransac_px: essential-matrix inlier threshold (MAGSAC++), pixels.
        plane_px: road-homography inlier threshold, pixels.
        max_tilt_deg: the road plane's largest tilt from the calibrated ground, degrees.
        tilt_sigma_deg: how far the road's normal may move between pairs (vehicle pitch, changes of grade),
            sigma in degrees. The tilt prior of a fit is centred on the road normal tracked so far (the
            calibrated one at first, uncertain by ``calib_tilt_deg``), with sigma
            ``sqrt(tilt_sigma² + calib_tilt² / (1 + n))`` after n accepted consecutive fits; each moves the
            tracked normal by ``max(normal_gain, 1 / (1 + n))`` of the way (a running mean, then a moving one).
        min_matches: fewer tracks or essential inliers gives ok=False.
        min_road_inliers: fewer road inliers means no road scale for the pair.
        min_parallax_px: median flow below this gives ok=False (low_parallax).
        max_accel: the vehicle's largest plausible acceleration, m/s² (scale gate's prediction).
        gate_sigma: a road scale further than this many sigmas from the prediction is replaced by it.
        sigma_floor_px: lower bound of the residual sigmas used for the covariances.
        scale_floor: relative sigma of the scale added in quadrature in the scale gate and the speed filter
            (the road is not a perfect plane).
        cov_scale_floor: relative sigma of the scale added in quadrature to the edges' covariance,
            calibrated on the simulator's demo world (the consecutive edges' NEES, docs/mono_ground.md).
            The raw chain does not depend on it.
        cov_floor: sigmas (m, m, rad) added in quadrature to every covariance.
        seed: RANSAC seed (mixed with the frame indices).
        track_depth: how many frames back a frame's track table reaches: pairs (j - d, j) with
            d ≤ track_depth take their correspondences from it (the graph's skip edges).
        road_on_skips: fit the road on skip edges too. By default a skip edge (a pair whose frame j
            was matched before) takes the scale predicted from the speed without a road fit when
            the consecutive pair of frame j has just measured that speed from the road: on the
            KITTI 06 snippet its road scales were further from the truth than the prediction (mean
            |ratio - 1| 4.7 % against 4.2 % at k-2). Otherwise (no speed yet, or a consecutive pair
            without a road scale, as when the vehicle stops) it fits the road.
        track_win_px: KLT window of the per-frame tracking, pixels (the road's re-tracking keeps 21 × 21).
        lane_m: half-width of the lane whose tracks fit the road, metres (the corridor of ``corridor_m``
            only places the weak road corners): on the KITTI 07 snippet's narrow streets a corridor of
            ±5 m holds parked cars, kerbs and pavement and its steps came out 3-7 % short on the straights.
        bend_lane: bend the lane along the pair's curvature (its essential-matrix yaw over the distance
            predicted from the speed), so that in a turn it follows the road rather than the verge ahead.
        max_curvature: the largest curvature the lane is bent to, 1/m.
        yaw_from_essential: a road-scaled pair takes its heading change from the essential matrix (all
            the epipolar inliers) and its translation from the road fit. The road fit's own heading lagged
            the simulator's turns (chained consecutive steps +4.0° over test world 30's −90°, +2.8° over
            the turn-heavy world 77's −154°, against +1.6° and +0.7° from the essential matrix).
    """

    name = "mono-ground"
    description = "training-free metric monocular VO: essential matrix for the motion, the road plane for the scale"
    metric_scale = True
    has_covariance = True

    def __init__(
        self,
        camera: Camera,
        max_features: int = 600,
        road_features: int = 600,
        road_quality: float = 0.001,
        x_range: tuple[float, float] = (3.0, 30.0),
        max_footprint_m: float = 0.5,
        corridor_m: float = 5.0,
        ransac_px: float = 1.0,
        plane_px: float = 1.0,
        max_tilt_deg: float = 8.0,
        tilt_sigma_deg: float = 0.3,
        calib_tilt_deg: float = 0.0,
        normal_gain: float = 0.1,
        min_matches: int = 30,
        min_road_inliers: int = 15,
        min_parallax_px: float = 0.5,
        max_accel: float = 4.0,
        gate_sigma: float = 4.0,
        sigma_floor_px: float = 0.3,
        scale_floor: float = 0.02,
        cov_scale_floor: float = 0.04,
        cov_floor: tuple[float, float, float] = (0.01, 0.01, 0.0005),
        seed: int = 0,
        track_depth: int = 3,
        road_on_skips: bool = False,
        track_win_px: int = 15,
        lane_m: float = 2.0,
        bend_lane: bool = True,
        max_curvature: float = 0.1,
        yaw_from_essential: bool = True,
    ):
        n0, h = ground_normal(camera.T_body_cam)
        if not h > 0:
            raise BevfgError(f"mono-ground: the camera must be above the ground (T_body_cam height {h:g} m)")
        self.camera = camera
        self.K = np.asarray(camera.K, dtype=np.float64)
        self.K_inv = np.linalg.inv(self.K)
        self.f = float(np.sqrt(self.K[0, 0] * self.K[1, 1]))
        self.T_body_cam = np.asarray(camera.T_body_cam, dtype=np.float64)
        self.n0, self.h = n0, h
        self.max_features, self.road_features, self.road_quality = int(max_features), int(road_features), road_quality
        self.x_max = min(float(x_range[1]), float(np.sqrt(max_footprint_m * self.f * h)))
        self.road = road_mask(camera, (float(x_range[0]), self.x_max), float(corridor_m))
        if not self.road.any():
            raise BevfgError("mono-ground: the camera sees no ground in the road corridor (check T_body_cam)")
        self._corridor_m = float(corridor_m)
        # road corridors and their complements, by curvature bin
        self._masks: dict[int, tuple[np.ndarray, np.ndarray]] = {0: (self.road, cv2.bitwise_not(self.road))}
        self.ransac_px, self.plane_px = float(ransac_px), float(plane_px)
        self.max_tilt_deg, self.tilt_sigma_deg = float(max_tilt_deg), float(tilt_sigma_deg)
        self.normal_gain, self.calib_tilt_deg = float(normal_gain), float(calib_tilt_deg)
        self.min_matches, self.min_road_inliers = int(min_matches), int(min_road_inliers)
        self.min_parallax_px = float(min_parallax_px)
        self.max_accel, self.gate_sigma = float(max_accel), float(gate_sigma)
        self.sigma_floor_px, self.scale_floor = float(sigma_floor_px), float(scale_floor)
        self.cov_scale_floor = float(cov_scale_floor)
        self.cov_floor = np.diag(np.square(np.asarray(cov_floor, dtype=np.float64)))
        self.seed = int(seed)
        self.track_depth = int(track_depth)
        self.road_on_skips = bool(road_on_skips)
        self.track_win_px = int(track_win_px)
        self.x_min = float(x_range[0])
        self.yaw_from_essential = bool(yaw_from_essential)
        self.lane_m, self.bend_lane, self.max_curvature = float(lane_m), bool(bend_lane), float(max_curvature)
        self._speed: tuple[float, float, float] | None = None  # (speed m/s, its sigma, time it was measured)
        self._last_j = -1
        self._normal = n0.copy()  # the road normal tracked over accepted fits (prior of the next fit)
        self._n_fits = 0  # accepted consecutive road fits
        self._rejected = 0  # road scales rejected in a row by the gate
        self._curvature = 0.0  # of the last consecutive pair (the next frame's corners' corridor bends with it)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "camera_height_m": self.h,
            "road_x_max_m": self.x_max,
            "road_fraction": float(np.mean(self.road > 0)),
            "features": f"{self.max_features} + {self.road_features} road",
        }

    # ------------------------------------------------------------------ encode

    def encode(self, image: np.ndarray, k: int, t: float, attitude=None) -> FrameCode:
        self.check_attitude(attitude)
        gray = gray_uint8(image, "mono-ground")
        if gray.shape != self.road.shape:
            raise BevfgError(
                f"mono-ground: image is {gray.shape[1]}x{gray.shape[0]}, "
                f"the camera is {self.camera.width}x{self.camera.height}"
            )
        pts = []
        road, off_road = self._road_masks(self._curvature)
        for mask, n, q in (
            (off_road, self.max_features, 0.01),
            (road, self.road_features, self.road_quality),
        ):
            c = cv2.goodFeaturesToTrack(gray, n, q, 8, mask=mask, blockSize=7)
            if c is not None:
                pts.append(c.reshape(-1, 2))
        kpts = np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, 2), np.float32)
        return FrameCode(int(k), float(t), _Frame(gray, kpts, road))

    # ------------------------------------------------------------------ match

    def correspondences(self, code_i: FrameCode, code_j: FrameCode) -> tuple[np.ndarray, np.ndarray]:
        """Tracked pixels (M, 2) in frame i and frame j (forward-backward checked).

        The first pair a frame j is matched in (the pipeline's consecutive pair) tracks frame i's
        points into it: off the road corridor the tracks that reached frame i, topped up with frame
        i's own corners where no track is near, up to ``max_features``; in it frame i's own road
        corners (``road_features``; the road fit and its re-tracking start from corners, as a
        pair of fresh tracks does), and up to ``road_features / 2`` of the road tracks that reached
        frame i are carried on for the skip edges only (they fit the road before there is a speed
        to predict from). One KLT pass per frame. Frame j keeps them with their
        positions in the ``track_depth`` frames before it (:class:`bevfg.frontends.tracks.Tracks`), and a later pair
        (i', j) with i' among those frames takes its correspondences from that table instead of
        tracking again. Any other pair tracks frame i's corners afresh.
        """
        fi, fj = code_i.data, code_j.data
        if fj.tracks is None:
            fj.tracks = self._track_on(fi, fj)
            return fj.tracks.pairs(1)
        d = fj.tracks.column(fi.gray)
        if d is not None:
            return fj.tracks.pairs(d)
        if len(fi.corners) < 2:
            return np.zeros((0, 2)), np.zeros((0, 2))
        return klt(fi.gray, fj.gray, fi.corners)

    def _track_on(self, fi: _Frame, fj: _Frame) -> Tracks:
        """Frame i's tracks, topped up by its corners off the road, and its road corners, tracked into
        frame j: the table of frame j."""
        prev = fi.tracks
        old = prev.pts if prev is not None else np.zeros((0, self.track_depth + 1, 2))
        old_road = _on_road(fi.road, old[:, 0])
        drop = np.flatnonzero(old_road)[self.road_features // 2 :]  # carried road tracks: at most half as many
        old, old_road = np.delete(old, drop, axis=0), np.delete(old_road, drop)
        fresh = fi.corners.astype(np.float64)
        fresh_road = _on_road(fi.road, fresh)
        if len(old) and len(fresh):  # off the road a corner near a track is that track
            crowded = ~fresh_road & near(fresh, old[~old_road, 0], fi.gray.shape, 8)
            fresh, fresh_road = fresh[~crowded], fresh_road[~crowded]
        off = np.flatnonzero(~fresh_road)[: max(self.max_features - int(np.sum(~old_road)), 0)]  # strongest first
        keep = np.sort(np.concatenate([off, np.flatnonzero(fresh_road)[: self.road_features]]))
        hist = np.full((len(keep), old.shape[1], 2), np.nan)
        hist[:, 0] = fresh[keep]
        pts = np.concatenate([old, hist])
        chain_only = np.r_[old_road, np.zeros(len(keep), bool)]  # road tracks carried on: skip edges only
        if len(pts) < 2:
            return Tracks(np.zeros((0, self.track_depth + 1, 2)), (fi.gray,), np.zeros(0, bool))
        ok, p_j = klt_mask(fi.gray, fj.gray, pts[:, 0].astype(np.float32), win=self.track_win_px)
        table = np.concatenate([p_j[ok][:, None], pts[ok, :-1]], axis=1)
        grays = (fi.gray,) + (prev.grays[: self.track_depth - 1] if prev is not None else ())
        return Tracks(table, grays, chain_only[ok])

    CURVATURE_BIN = 0.01  # 1/m: the corners' corridor is bent to the last pair's curvature in these steps

    def _road_masks(self, curvature: float) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) uint8 road corridor bent to ``curvature`` (rounded to ``CURVATURE_BIN``) and its
        complement (cached)."""
        b = round(curvature / self.CURVATURE_BIN)
        if b not in self._masks:
            x_range = (self.x_min, self.x_max)
            road = road_mask(self.camera, x_range, self._corridor_m, b * self.CURVATURE_BIN)
            self._masks[b] = (road, cv2.bitwise_not(road))
        return self._masks[b]

    def _in_lane(self, p_i: np.ndarray, R: np.ndarray, t: np.ndarray, dt: float) -> tuple[np.ndarray, float]:
        """(N,) bool: frame-i pixels (N, 2) whose ground point lies in the lane ahead, bent by the pair's
        curvature (its yaw over the distance predicted from the speed; straight without a speed); and
        that curvature, 1/m."""
        xy, down = ground_points(self.camera, p_i)
        curvature = 0.0
        if self.bend_lane and self._speed is not None and dt > 0 and self._speed[0] * dt > 0.05:
            yaw = float(se2_xyt(body_motion(R, t, 1.0, self.T_body_cam))[2])
            curvature = float(np.clip(yaw / (self._speed[0] * dt), -self.max_curvature, self.max_curvature))
        return down & in_lane(xy, (self.x_min, self.x_max), self.lane_m, curvature), curvature

    def _normalised(self, p: np.ndarray) -> np.ndarray:
        return (np.c_[p, np.ones(len(p))] @ self.K_inv.T)[:, :2]

    def _failed(self, code_i, code_j, failure: MatchFailure, diag: dict) -> RelativePose:
        return RelativePose(code_i.k, code_j.k, np.eye(3), UNINFORMATIVE_COV.copy(), 0.0, False, diag, failure)

    def match(self, code_i: FrameCode, code_j: FrameCode, prior: np.ndarray | None = None) -> RelativePose:
        """T_ij (pose of frame j seen from frame i) in metres with covariance; never raises on image content.

        ``prior`` is not used. A consecutive pair with a road scale updates the speed that later
        pairs' scales are gated against (the pipeline matches the consecutive pair first).
        """
        p_i, p_j = self.correspondences(code_i, code_j)
        diag: dict[str, float] = {"n_matches": float(len(p_i))}
        if len(p_i) < self.min_matches:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_MATCHES, diag)
        flow = float(np.median(np.linalg.norm(p_j - p_i, axis=1)))
        diag["median_flow_px"] = flow
        if flow < self.min_parallax_px:
            return self._failed(code_i, code_j, MatchFailure.LOW_PARALLAX, diag)
        sol = essential_motion(p_i, p_j, self.K, self.ransac_px)
        if sol is None:
            return self._failed(code_i, code_j, MatchFailure.ESSENTIAL_FAILED, diag)
        R, t, inl = sol
        diag["n_essential_inliers"] = float(inl.sum())
        if inl.sum() < self.min_matches:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_INLIERS, diag)
        x_i, x_j = self._normalised(p_i), self._normalised(p_j)
        on_road, curvature = self._in_lane(p_i, R, t, code_j.t - code_i.t)  # the road fit has its own RANSAC
        if code_j.k > self._last_j:
            self._curvature = curvature
        tilt = float(np.hypot(self.tilt_sigma_deg, self.calib_tilt_deg / np.sqrt(1 + self._n_fits)))
        epi = (x_i[inl & ~on_road], x_j[inl & ~on_road])
        plane = None
        fresh_speed = self._speed is not None and self._speed[2] >= code_j.t  # measured by (j-1, j)
        if code_j.k > self._last_j or self.road_on_skips or not fresh_speed:
            plane = self._road_fit((x_i[on_road], x_j[on_road]), epi, R, t, tilt)
        if plane is not None:  # track the road again through the fit's homography
            plane = self._retracked_fit(code_i, code_j, p_i[on_road], plane, R, t, epi)
        if plane is not None and _tilt(plane.normal, self.n0) > self.max_tilt_deg:
            plane = None  # beyond the mounting's bound from the calibration, whatever the tracked normal
        x_i, x_j = x_i[inl], x_j[inl]
        diag["n_road"] = float(on_road.sum())
        scale = self._scale(code_i, code_j, plane, diag)
        if scale is None:
            return self._failed(code_i, code_j, MatchFailure.TOO_FEW_INLIERS, diag)
        s, var_s = scale
        yaw_epipolar = None
        if plane is not None and diag["scale_source"] == 1.0:
            if self.yaw_from_essential:
                yaw_epipolar = float(se2_xyt(body_motion(R, t, s, self.T_body_cam))[2])
            R, t = plane.R, plane.t
            cov6 = plane.cov.copy()
            cov6[5, 5] += (self.cov_scale_floor * s) ** 2
        else:
            cov6 = np.zeros((6, 6))
            cov6[:5, :5], _ = motion_covariance(R, t, x_i, x_j, self.f, self.sigma_floor_px)
            cov6[5, 5] = var_s
        T = body_motion(R, t, s, self.T_body_cam)
        if yaw_epipolar is not None:  # the road fit's translation, the essential matrix's heading change
            T = se2(*se2_xyt(T)[:2], yaw_epipolar)
        cov = body_covariance(R, t, s, cov6, self.T_body_cam) + self.cov_floor
        diag.update({"scale": s, "scale_sigma": float(np.sqrt(cov6[5, 5]))})
        diag["yaw_deg"] = float(np.degrees(se2_xyt(T)[2]))
        return RelativePose(code_i.k, code_j.k, T, cov, float(inl.sum()), True, diag)

    def _update_speed(self, accepted, road, dt: float, t: float) -> None:
        """Kalman update of the speed (constant speed, acceleration noise ``max_accel``) by an accepted road scale.

        Three rejected road scales in a row restart the speed from the road (the prediction was wrong).
        """
        if accepted is None:
            self._rejected += road is not None
            if self._rejected < 3 or road is None:
                return
            accepted = road
        self._rejected = 0
        z, r = accepted[0] / dt, accepted[1] / dt**2
        if self._speed is None:
            self._speed = (z, float(np.sqrt(r)), t)
            return
        v, sv, t0 = self._speed
        p = sv**2 + (self.max_accel * (t - t0)) ** 2
        gain = p / (p + r)
        self._speed = (v + gain * (z - v), float(np.sqrt((1 - gain) * p)), t)

    def _road_fit(self, road, epi, R, t, sigma_tilt_deg):
        return fit_road_motion(
            road, epi, R, t, self.f, self._normal, self.h, self.plane_px, self.max_tilt_deg, sigma_tilt_deg,
            self.sigma_floor_px, self.min_road_inliers,
        )  # fmt: skip

    def _retracked_fit(self, code_i, code_j, p_road, plane, R, t, epi):
        """The road fit of tracks found again in frame j warped by the first fit's road homography.

        KLT assumes a patch that only translates; a road patch ahead also expands, and its tracks then
        lag (about 4 % of the flow on rendered roads). In frame j warped onto frame i by the road's
        homography the road does not move, so the residual tracks are unbiased; the pair is refitted
        on them (same R, t start). Returns the first fit when the second one fails.
        """
        gi, gj = code_i.data.gray, code_j.data.gray
        H = self.K @ (plane.R + np.outer(plane.t, plane.normal * plane.scale / self.h)) @ self.K_inv  # i -> j
        warped = cv2.warpPerspective(gj, H, (gj.shape[1], gj.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        q_i, q_w = klt(gi, warped, p_road.astype(np.float32), levels=1)  # residual motion: small
        if len(q_i) < self.min_road_inliers:
            return plane
        hw = np.c_[q_w, np.ones(len(q_w))] @ H.T
        q_j = hw[:, :2] / hw[:, 2:3]
        tilt = float(np.hypot(self.tilt_sigma_deg, self.calib_tilt_deg / np.sqrt(1 + self._n_fits)))
        again = self._road_fit((self._normalised(q_i), self._normalised(q_j)), epi, R, t, tilt)
        return plane if again is None else again

    def _scale(self, code_i, code_j, plane, diag: dict) -> tuple[float, float] | None:
        """(scale, its variance) of the pair: the road's, or the prediction from the last speed (see module doc)."""
        dt = code_j.t - code_i.t
        pred = None
        if self._speed is not None and dt > 0:
            v, sv, t0 = self._speed
            gap = max(code_j.t - t0, dt)
            pred = (v * dt, np.hypot(sv * dt, self.max_accel * gap * dt))
        road = None
        if plane is not None:
            var = plane.sigma**2 + (self.scale_floor * plane.scale) ** 2
            road = (plane.scale, var)
            diag.update({"road_scale": plane.scale, "road_tilt_deg": plane.tilt_deg, "road_rms_px": plane.rms_px})
            diag.update(plane.diagnostics)
        use = road
        if road is not None and pred is not None:
            if abs(road[0] - pred[0]) > self.gate_sigma * np.sqrt(road[1] + pred[1] ** 2):
                use = None  # a jump: the road fit of this pair is not believed
        if use is None and pred is not None:
            use = (pred[0], pred[1] ** 2 + (self.cov_scale_floor * pred[0]) ** 2)
            diag["scale_source"] = 2.0
        elif use is not None:
            diag["scale_source"] = 1.0
        if code_j.k > self._last_j and dt > 0:  # the consecutive pair: update the speed and the road normal
            self._update_speed(road if use is road else None, road, dt, code_j.t)
            if use is road and road is not None:
                gain = max(self.normal_gain, 1.0 / (1 + self._n_fits))
                n = (1 - gain) * self._normal + gain * plane.normal
                self._normal = n / np.linalg.norm(n)
                self._n_fits += 1
        self._last_j = max(self._last_j, code_j.k)
        return use
