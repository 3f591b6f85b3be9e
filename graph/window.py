"""GTSAM's fixed-lag smoother over the last frames, what left it, and the batch solve.

:class:`FixedLagWindow` keeps the frames added (ids, stamps, smoother clock), which pose
and bias states are still in the fixed-lag smoother, the estimates (and covariances)
frames had when they left it, and every factor of the sequence for the full-batch
Levenberg-Marquardt solve. The clock is the number of frames added so far (not the
frame id nor the timestamp): the window always holds the last ``window`` frames,
whatever gaps there are in the frame ids or the stamps. The one wheel scale state is
re-stamped every frame so that it never leaves the window. The fixed-lag output is each
frame's estimate when it left the window, chained (:mod:`graph.chain`) with
``outputs: chained``: the step into a frame is taken from the solve in which its
predecessor left, the heading from the solve in which it left.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

import gtsam
import numpy as np

from bevfg.geometry import se2_relative, se2_xyt
from bevfg.types import Trajectory
from graph.chain import chain_step, chained, window_shift
from graph.config import GraphConfig, OutputModel, SmootherKind
from graph.errors import GraphInputError
from graph.factors import BiasLink, FrameFactors, from_pose2, to_pose2
from graph.keys import SCALE_KEY, bias_key, pose_key

__all__ = ["FixedLagWindow"]


class FixedLagWindow:
    """The fixed-lag smoother (iSAM2 or batch LM over ``cfg.window`` frames) and its bookkeeping.

    Attributes:
        ids, stamps: frame ids and stamps (s) in the order added.
        seq: frame id -> smoother clock (order added).
        poses, biases: frame ids whose X(k), B(k) are in the smoother (oldest first).
        final, final_bias: estimates of the frames (bias states) that left the window.
        cov_final: their marginal covariances (``record_covariance``).
        step_final: frame id -> (3, 3) step into it from its predecessor, in the solve in
            which the predecessor left the window.
        has_scale: whether the wheel scale state exists.
    """

    def __init__(self, cfg: GraphConfig):
        self.cfg = cfg
        self.lag = float(cfg.window - 1)
        if cfg.smoother is SmootherKind.INCREMENTAL:
            params = gtsam.ISAM2Params()
            params.setRelinearizeThreshold(cfg.relinearize_threshold)
            params.relinearizeSkip = 1
            self._fls = gtsam.IncrementalFixedLagSmoother(self.lag, params)
        else:
            self._fls = gtsam.BatchFixedLagSmoother(self.lag, gtsam.LevenbergMarquardtParams())
        self.ids: list[int] = []
        self.stamps: list[float] = []
        self.seq: dict[int, int] = {}
        self.poses: deque[int] = deque()
        self.biases: deque[int] = deque()
        self.final: dict[int, np.ndarray] = {}
        self.final_bias: dict[int, float] = {}
        self.cov_final: dict[int, np.ndarray] = {}
        self.step_final: dict[int, np.ndarray] = {}
        self.has_scale = False
        self._solved: dict[int, np.ndarray] = {}  # the last solve's oldest two and newest poses
        self._all = gtsam.NonlinearFactorGraph()  # every factor, for the batch solve
        self._batch: tuple[int, gtsam.Values] | None = None
        self._batch_marginals: tuple[int, gtsam.Marginals] | None = None

    # ------------------------------------------------------------------ the window

    def holds(self, k: int, n: int) -> bool:
        """Whether frame k's pose is in the window at clock n."""
        return k in self.poses and self.seq[k] >= n - self.lag

    def estimate(self, k: int) -> np.ndarray:
        """(3, 3) current estimate of a frame in the window."""
        return from_pose2(self._fls.calculateEstimatePose2(pose_key(k)))

    def current(self, k: int) -> np.ndarray:
        """(3, 3) latest estimate of any frame: in the window, else when it left it."""
        return self.final[k] if k in self.final else self.estimate(k)

    def marginalise(self, n: int) -> None:
        """Frames (and bias states) leaving the window at clock n: keep their final estimates."""
        while self.poses and self.seq[self.poses[0]] < n - self.lag:
            f = self.poses.popleft()
            self.final[f] = self.estimate(f)
            if self.cfg.record_covariance:
                self.cov_final[f] = self.marginal(f)
            if self.poses:
                self.step_final[self.poses[0]] = se2_relative(self.final[f], self.estimate(self.poses[0]))
        while self.biases and self.seq[self.biases[0]] < n - self.lag:
            f = self.biases.popleft()
            self.final_bias[f] = self._fls.calculateEstimateDouble(bias_key(f))

    def bias_link(self, n: int, t: float) -> BiasLink | None:
        """The latest bias state still in the window at clock n, for a new frame at stamp ``t``."""
        if self.biases and self.seq[self.biases[-1]] >= n - self.lag:
            b_prev = self.biases[-1]
            dt_b = t - self.stamps[self.seq[b_prev]]
            return BiasLink(b_prev, dt_b, self._fls.calculateEstimateDouble(bias_key(b_prev)))
        return None

    def update(self, new: FrameFactors, k: int, t: float) -> None:
        """Add frame k (stamp ``t``) with its factors and values to the smoother."""
        n = len(self.ids)
        if self.has_scale:
            new.stamps[SCALE_KEY] = float(n)  # the one scale state never leaves the window
        self._fls.update(new.graph, new.values, new.stamps)
        self._all.push_back(new.graph)
        self._batch = None
        self._batch_marginals = None
        self.ids.append(k)
        self.stamps.append(t)
        self.seq[k] = n
        self.poses.append(k)

    def online_pose(self, k: int, T_prev: np.ndarray | None) -> np.ndarray:
        """(3, 3) online output of the newest frame k, after its update.

        Its estimate with ``outputs: estimate`` or for the first frame (``T_prev`` None);
        chained (:mod:`graph.chain`) from ``T_prev``, the previous frame's online output,
        with ``chained``: moved by the step into k of this solve and by this solve's move of
        the previous frame relative to the window's oldest frame, with k's heading.
        """
        est = self.estimate(k)
        if self.cfg.outputs is OutputModel.ESTIMATE:
            return est
        out = est
        if T_prev is not None:
            kp, o = self.ids[-2], self.poses[0]
            T_kp, T_o = self.estimate(kp), self.estimate(o)
            shift = window_shift(self._solved[o], self._solved[kp], T_o, T_kp)
            out = chain_step(T_prev, se2_relative(T_kp, est), float(se2_xyt(est)[2]), shift)
        self._solved = {f: self.estimate(f) for f in list(self.poses)[:2]}
        self._solved[k] = est
        return out

    def marginal(self, k: int) -> np.ndarray:
        """(3, 3) marginal covariance of X(k) in the window."""
        if self.cfg.smoother is SmootherKind.INCREMENTAL:
            return np.asarray(self._fls.marginalCovariance(pose_key(k)))
        window_factors = gtsam.NonlinearFactorGraph()
        all_factors = self._fls.getFactors()
        for idx in range(all_factors.size()):
            f = all_factors.at(idx)
            if f is not None:
                window_factors.push_back(f)
        marginals = gtsam.Marginals(window_factors, self._fls.calculateEstimate())
        return np.asarray(marginals.marginalCovariance(pose_key(k)))

    # ------------------------------------------------------------------ outputs

    def trajectory(self, poses: Iterable[np.ndarray]) -> Trajectory:
        """Trajectory of the frames added with ``poses`` (one (3, 3) per frame)."""
        P = np.array(list(poses)).reshape(-1, 3, 3)
        return Trajectory(np.asarray(self.stamps), P, np.asarray(self.ids, dtype=np.int64))

    def smoothed_poses(self) -> list[np.ndarray]:
        """(3, 3) per frame: its estimate when it left the window, the window's for the others.

        With ``outputs: chained`` the positions are chained from the steps of the solves in
        which each predecessor left (:attr:`step_final`; the window's own for the frames
        after the window's oldest), with the headings of those estimates.
        """
        window = set(self.poses)
        est = [self.estimate(k) if k in window else self.final[k] for k in self.ids]
        if self.cfg.outputs is OutputModel.ESTIMATE or not est:
            return est
        steps = [
            self.step_final[k] if k in self.step_final else se2_relative(est[i - 1], est[i])
            for i, k in enumerate(self.ids[1:], start=1)
        ]
        return list(chained(np.array(est), np.array(steps).reshape(-1, 3, 3)))

    def smoothed_bias(self) -> dict[int, float]:
        """Bias (rad/s) per frame with a bias state: when it left the window, the window's for the others."""
        out = dict(self.final_bias)
        out.update({k: self._fls.calculateEstimateDouble(bias_key(k)) for k in self.biases})
        return out

    def scale(self) -> float:
        """Current estimate of the wheel scale error s."""
        return self._fls.calculateEstimateDouble(SCALE_KEY)

    def batch_values(self) -> gtsam.Values:
        """Levenberg-Marquardt over every factor, from the fixed-lag estimates (cached until the next update)."""
        if self._batch is not None and self._batch[0] == len(self.ids):
            return self._batch[1]
        if not self.ids:
            raise GraphInputError("no frames added yet")
        init = gtsam.Values()
        window, bias_window = set(self.poses), set(self.biases)
        for k in self.ids:
            init.insert(pose_key(k), to_pose2(self.estimate(k) if k in window else self.final[k]))
        for k in self.biases:
            init.insert(bias_key(k), self._fls.calculateEstimateDouble(bias_key(k)))
        for k, b in self.final_bias.items():
            if k not in bias_window:
                init.insert(bias_key(k), b)
        if self.has_scale:
            init.insert(SCALE_KEY, self._fls.calculateEstimateDouble(SCALE_KEY))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.cfg.batch_max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(self._all, init, params).optimize()
        self._batch = (len(self.ids), result)
        return result

    def batch_marginal(self, k: int) -> np.ndarray:
        """(3, 3) marginal covariance of X(k) in the batch solution."""
        if self._batch_marginals is None or self._batch_marginals[0] != len(self.ids):
            self._batch_marginals = (len(self.ids), gtsam.Marginals(self._all, self.batch_values()))
        return np.asarray(self._batch_marginals[1].marginalCovariance(pose_key(k)))
