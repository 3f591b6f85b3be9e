"""Two-view motion of a calibrated camera and its uncertainty, projected onto the ground plane.

- :func:`essential_motion`: the five-point essential matrix in MAGSAC++ and ``cv2.recoverPose``'s
  cheirality test -> ``X_j = R X_i + t`` with a unit t, and the inliers that pass both.
- :func:`motion_covariance`: the Gauss-Newton covariance ``σ² (JᵀJ)⁻¹`` of the five motion
  parameters (a rotation perturbation ``ω``, ``R' = exp(ω) R``, and two angles that tilt t) from
  the inliers' Sampson distances (their analytic Jacobian: :func:`sampson_jacobian`), σ² their
  residual variance (floored).
- :func:`body_motion` / :func:`body_covariance`: the motion with translation ``s t`` as the body's
  SE(2) relative pose T_ij and the (x, y, θ) covariance propagated from (ω, t angles, s) by
  central differences.

Pure functions of numpy arrays, except :func:`essential_motion` (OpenCV).
"""

from __future__ import annotations

import cv2
import numpy as np

from bevfg.geometry import camera_to_body, se2_log, se3, se3_inverse, se3_to_se2, so3_exp

__all__ = [
    "body_covariance",
    "body_motion",
    "essential_motion",
    "motion_covariance",
    "perturbed",
    "sampson_jacobian",
    "sampson_px",
    "tangent_basis",
]


def essential_motion(p_i: np.ndarray, p_j: np.ndarray, K: np.ndarray, thresh_px: float = 1.0):
    """``(R, t, inliers)`` of pixel matches (N, 2) -> (3, 3), unit (3,), (N,) bool; None when no E is found.

    The inliers pass both the essential matrix (MAGSAC++, ``thresh_px``) and the cheirality test.
    """
    try:
        E, mask = cv2.findEssentialMat(p_i, p_j, K, method=cv2.USAC_MAGSAC, prob=0.999, threshold=thresh_px)
    except cv2.error:
        return None
    if E is None or mask is None or E.ndim != 2 or E.shape[0] < 3 or E.shape[1] != 3:
        return None
    E = E[:3]  # several solutions come stacked (3k, 3); the first has the most support
    mask = mask.copy()
    _, R, t, mask_pose = cv2.recoverPose(E, p_i, p_j, K, mask=mask)
    t = t.reshape(3)
    norm = float(np.linalg.norm(t))
    if not np.isfinite(norm) or norm < 1e-12:
        return None
    return R, t / norm, mask_pose.ravel() > 0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (``np.cross`` is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _hat(v: np.ndarray) -> np.ndarray:
    """(3, 3) skew matrix of (3,) v: ``_hat(v) @ x = v × x``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def tangent_basis(t: np.ndarray) -> np.ndarray:
    """(2, 3) two unit vectors orthogonal to t and to each other."""
    t = np.asarray(t, dtype=np.float64)
    a = np.eye(3)[int(np.argmin(np.abs(t)))]
    b1 = _cross(t, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, _cross(t, b1)])


def perturbed(R: np.ndarray, t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R', t') for p = (ω (3), two t angles): R' = exp(ω) R, t' = normalised(t + p3 b1 + p4 b2)."""
    B = tangent_basis(t)
    t2 = t + p[3] * B[0] + p[4] * B[1]
    return so3_exp(p[:3]) @ R, t2 / np.linalg.norm(t2)


def sampson_px(R: np.ndarray, t: np.ndarray, x_i: np.ndarray, x_j: np.ndarray, f: float) -> np.ndarray:
    """Signed Sampson distances (N,) in pixels of normalised matches (N, 2) under ``E = [t]x R``."""
    E = _hat(t) @ R
    a = np.c_[x_i, np.ones(len(x_i))]
    b = np.c_[x_j, np.ones(len(x_j))]
    Ea = a @ E.T
    Etb = b @ E
    num = np.sum(b * Ea, axis=1)
    den = np.sqrt(Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2)
    return f * num / np.maximum(den, 1e-15)


def sampson_jacobian(R: np.ndarray, t: np.ndarray, x_i: np.ndarray, x_j: np.ndarray, f: float):
    """Sampson distances (N,) in pixels and their Jacobian (N, 5) in (ω, t angles) of :func:`perturbed` at 0.

    With ``E = [t]x R``, ``R' = exp(ω) R`` moves E by ``[t]x [e_k]x R`` per unit ω_k and the t angles
    by ``[b_k]x R`` (b_k of :func:`tangent_basis`); the distance ``f num / den`` (num = x_jᵀ E x_i,
    den the norm of the epipolar lines' first two coordinates) is differentiated by the quotient rule.
    """
    tx = _hat(t)
    B = tangent_basis(t)
    D = np.stack([tx @ _hat(e) @ R for e in np.eye(3)] + [_hat(b) @ R for b in B])  # (5, 3, 3) dE
    E = tx @ R
    n = len(x_i)
    a = np.ones((n, 3))
    a[:, :2] = x_i
    b = np.ones((n, 3))
    b[:, :2] = x_j
    Ea, Etb = a @ E.T, b @ E
    num = np.sum(b * Ea, axis=1)
    den = np.maximum(np.sqrt(Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2), 1e-15)
    dEa = (a @ D.reshape(15, 3).T).reshape(n, 5, 3)  # [n, k, :] = D_k a_n
    dEtb = (b @ D.transpose(0, 2, 1).reshape(15, 3).T).reshape(n, 5, 3)  # D_kᵀ b_n
    dnum = np.sum(dEa * b[:, None, :], axis=2)
    dden = np.sum(Ea[:, None, :2] * dEa[..., :2] + Etb[:, None, :2] * dEtb[..., :2], axis=2) / den[:, None]
    return f * num / den, f * (dnum / den[:, None] - (num / den**2)[:, None] * dden)


def motion_covariance(R, t, x_i, x_j, f: float, sigma_floor_px: float = 0.3) -> tuple[np.ndarray, float]:
    """(5, 5) covariance of (ω, t angles) at the solution and the residual sigma (pixels) it used.

    Args:
        R: (3, 3), t: (3,) unit; x_i, x_j: (N, 2) normalised inlier coordinates; f: focal, pixels.
    """
    r0, J = sampson_jacobian(R, t, x_i, x_j, f)
    sigma = max(float(np.sqrt(r0 @ r0 / max(len(r0) - 5, 1))), sigma_floor_px)
    info = J.T @ J
    return sigma**2 * np.linalg.pinv(info, rcond=1e-12), sigma


def body_motion(R: np.ndarray, t: np.ndarray, s: float, T_body_cam: np.ndarray) -> np.ndarray:
    """SE(2) T_ij (3, 3) of the body for the camera motion ``X_j = R X_i + s t`` (camera i points in camera j)."""
    T_cj_ci = se3(np.asarray(R, dtype=np.float64), float(s) * np.asarray(t, dtype=np.float64).reshape(3))
    return se3_to_se2(camera_to_body(se3_inverse(T_cj_ci), T_body_cam))


def body_covariance(R, t, s: float, cov6: np.ndarray, T_body_cam: np.ndarray) -> np.ndarray:
    """(3, 3) covariance of T_ij in its local tangent (x, y, θ) from the (6, 6) covariance of (ω, t angles, s)."""
    T0_inv = np.linalg.inv(body_motion(R, t, s, T_body_cam))

    def local(p: np.ndarray) -> np.ndarray:
        Rp, tp = perturbed(R, t, p[:5])
        return se2_log(T0_inv @ body_motion(Rp, tp, s + p[5], T_body_cam))

    eps = np.array([1e-6] * 5 + [1e-6 * max(abs(s), 1e-3)])
    J = np.empty((3, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps[k]
        J[:, k] = (local(d) - local(-d)) / (2 * eps[k])
    return J @ cov6 @ J.T
