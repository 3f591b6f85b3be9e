"""Lucas-Kanade tracks of a monocular front end and a frame's table of the tracks that reached it.

- :func:`klt_mask` / :func:`klt`: pyramidal Lucas-Kanade with a forward-backward check.
- :class:`Tracks`: the tracks that reached a frame, with their pixels in the frames before it, so
  that the pairs of a frame with its predecessors share one tracking pass.
- :func:`near`: which pixels lie near any of a set of others (to top up tracks with new corners).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Tracks", "klt", "klt_mask", "near"]


@dataclass(frozen=True)
class Tracks:
    """The tracks that reached a frame j: ``pts`` (N, D + 1, 2) their pixels in frames j, j-1, ..., j-D
    (NaN before a track began), ``grays`` the images of frames j-1, j-2, ... they were tracked from,
    and ``chain_only`` (N,) bool the tracks left out of the pair (j-1, j) (they serve longer pairs)."""

    pts: np.ndarray
    grays: tuple[np.ndarray, ...]
    chain_only: np.ndarray

    def column(self, gray: np.ndarray) -> int | None:
        """The column d ≥ 1 of ``pts`` that holds the frame whose image is ``gray`` (by identity); None if none."""
        return next((d + 1 for d, g in enumerate(self.grays) if g is gray), None)

    def pairs(self, d: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (M, 2) in frame j-d and in frame j of the tracks that go back d frames (for d = 1 less
        ``chain_only``)."""
        ok = ~np.isnan(self.pts[:, d, 0])
        if d == 1:
            ok &= ~self.chain_only
        return self.pts[ok, d].copy(), self.pts[ok, 0].copy()


def near(p: np.ndarray, q: np.ndarray, shape: tuple[int, int], radius: int) -> np.ndarray:
    """(N,) bool: pixels p (N, 2) within about ``radius`` px (cells of radius/2, dilated by one) of any of q (M, 2)."""
    cell = max(radius // 2, 1)
    occ = np.zeros((shape[0] // cell + 3, shape[1] // cell + 3), np.uint8)
    qc = np.clip(np.floor(q / cell).astype(int) + 1, 0, None)
    occ[np.minimum(qc[:, 1], occ.shape[0] - 1), np.minimum(qc[:, 0], occ.shape[1] - 1)] = 1
    occ = cv2.dilate(occ, np.ones((3, 3), np.uint8))
    pc = np.floor(p / cell).astype(int) + 1
    return occ[pc[:, 1], pc[:, 0]] > 0


def klt_mask(
    gi: np.ndarray, gj: np.ndarray, kpts: np.ndarray, levels: int = 3, win: int = 21
) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade (``win`` × ``win``) of (N, 2) float32 points from gi to gj: (N,) bool kept
    and (N, 2) pixels in gj.

    A point is kept when both directions converge, the backward track returns within 1 px and
    the forward one stays inside the image.
    """
    term = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    lk = {"winSize": (win, win), "maxLevel": levels, "criteria": term}
    p0 = kpts.reshape(-1, 1, 2)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(gi, gj, p0, None, **lk)
    p0b, st_b, _ = cv2.calcOpticalFlowPyrLK(gj, gi, p1, None, **lk)
    p0, p1, p0b = p0.reshape(-1, 2), p1.reshape(-1, 2), p0b.reshape(-1, 2)
    H, W = gj.shape
    good = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(p0b - p0, axis=1) < 1.0)
    good &= (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1)
    return good, p1.astype(np.float64)


def klt(gi: np.ndarray, gj: np.ndarray, kpts: np.ndarray, levels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Forward-backward checked tracks of (N, 2) float32 points from gi to gj: pixels (M, 2) in gi and gj."""
    good, p1 = klt_mask(gi, gj, kpts, levels)
    return kpts.reshape(-1, 2)[good].astype(np.float64), p1[good]
