"""SE(2) and SE(3) maths on numpy arrays: the one conventions module of bevfg.

Conventions (docs/conventions.md), used everywhere in the project:

- Vehicle **body** frame: x forward, y left, z up (metres, radians). The body origin
  lies on the ground plane below the camera.
- **Camera** frame: x right, y down, z forward. ``T_body_cam`` maps camera points into
  the body frame (``p_body = T_body_cam @ p_cam``).
- ``T_ab`` maps points in frame b into frame a: ``p_a = T_ab @ p_b``. A world pose of
  frame k is ``T_wk``.
- SE(2) poses are 3x3 homogeneous matrices, or ``(x, y, theta)`` vectors where a
  function says so. SE(3) poses are 4x4 homogeneous matrices.
- The relative pose of a frame pair (i, j) is ``T_ij = inv(T_wi) @ T_wj``: the pose of
  j seen from i. That is exactly GTSAM's ``BetweenFactorPose2(X(i), X(j), T_ij)``.
- Tangent vectors are ordered as GTSAM orders them: SE(2) ``(x, y, theta)`` (the
  translational part first), SE(3) ``(rho, phi)`` = (translation, rotation) here;
  note GTSAM's Pose3 uses (rotation, translation) — convert where that matters.
- Covariances of ``T_ij`` are 3x3 in the SE(2) tangent order ``(x, y, theta)``,
  expressed in the local frame (right perturbation ``T_ij @ exp(xi)``), as GTSAM
  expects for a BetweenFactorPose2 measurement.

Every function accepts a single pose or a batch with leading dimensions ``(..., 3, 3)``
or ``(..., 4, 4)`` and returns float64 arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "T_BODY_CAM_FORWARD",
    "body_from_camera_trajectory",
    "camera_to_body",
    "euler_zyx",
    "ground_plane_frame",
    "path_length",
    "pitched",
    "se2",
    "se2_adjoint",
    "se2_compose",
    "se2_exp",
    "se2_inverse",
    "se2_log",
    "se2_relative",
    "se2_to_se3",
    "se2_xyt",
    "se3",
    "se3_compose",
    "se3_exp",
    "se3_inverse",
    "se3_log",
    "se3_relative",
    "se3_to_se2",
    "so3_exp",
    "so3_log",
    "transform_points",
    "wrap_angle",
    "zyx_angles",
]

_SMALL = 1e-10

# Rotation from the camera axes (x right, y down, z forward) to the body axes
# (x forward, y left, z up): body x = cam z, body y = -cam x, body z = -cam y.
R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _forward_camera(height: float = 1.65) -> np.ndarray:
    """T_body_cam of a level, forward-looking camera ``height`` metres above the body."""
    T = np.eye(4)
    T[:3, :3] = R_BODY_CAM
    T[2, 3] = height
    return T


#: A level forward-looking camera 1.65 m above the ground (KITTI's camera height).
T_BODY_CAM_FORWARD = _forward_camera()


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi). Shape preserved."""
    theta = np.asarray(theta, dtype=np.float64)
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------- SE(2)


def se2(x, y, theta) -> np.ndarray:
    """SE(2) matrices from components. Broadcasts; returns (..., 3, 3)."""
    x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, theta)))
    c, s = np.cos(theta), np.sin(theta)
    T = np.zeros((*x.shape, 3, 3))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2] = c, -s, x
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2] = s, c, y
    T[..., 2, 2] = 1.0
    return T


def se2_xyt(T: np.ndarray) -> np.ndarray:
    """(x, y, theta) of SE(2) matrices: (..., 3, 3) -> (..., 3), theta in [-pi, pi)."""
    T = np.asarray(T, dtype=np.float64)
    theta = np.arctan2(T[..., 1, 0], T[..., 0, 0])
    return np.stack([T[..., 0, 2], T[..., 1, 2], wrap_angle(theta)], axis=-1)


def se2_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of SE(2) matrices (..., 3, 3), using R^T rather than a general inverse."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :2, :2], -1, -2)
    out = np.zeros_like(T)
    out[..., :2, :2] = R_t
    out[..., :2, 2] = -np.einsum("...ij,...j->...i", R_t, T[..., :2, 2])
    out[..., 2, 2] = 1.0
    return out


def se2_compose(T_ab: np.ndarray, T_bc: np.ndarray) -> np.ndarray:
    """T_ac = T_ab @ T_bc for SE(2) matrices (broadcasting)."""
    return np.asarray(T_ab, dtype=np.float64) @ np.asarray(T_bc, dtype=np.float64)


def se2_relative(T_wi: np.ndarray, T_wj: np.ndarray) -> np.ndarray:
    """T_ij = inv(T_wi) @ T_wj: the pose of j seen from i."""
    return se2_inverse(T_wi) @ np.asarray(T_wj, dtype=np.float64)


def _se2_V_coeffs(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a = sin(t)/t, b = (1 - cos(t))/t with Taylor series near 0."""
    small = np.abs(theta) < 1e-6
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, theta / 2.0 - theta**3 / 24.0, (1.0 - np.cos(t)) / t)
    return a, b


def se2_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map, tangent (..., 3) ordered (x, y, theta) -> (..., 3, 3).

    Matches ``gtsam.Pose2.Expmap``: translation = V(theta) @ (x, y).
    """
    xi = np.asarray(xi, dtype=np.float64)
    rho, theta = xi[..., :2], xi[..., 2]
    a, b = _se2_V_coeffs(theta)
    tx = a * rho[..., 0] - b * rho[..., 1]
    ty = b * rho[..., 0] + a * rho[..., 1]
    return se2(tx, ty, theta)


def se2_log(T: np.ndarray) -> np.ndarray:
    """Logarithm map (..., 3, 3) -> tangent (..., 3) ordered (x, y, theta)."""
    xyt = se2_xyt(T)
    theta = xyt[..., 2]
    a, b = _se2_V_coeffs(theta)
    det = a * a + b * b  # det of V = [[a, -b], [b, a]]
    x, y = xyt[..., 0], xyt[..., 1]
    rho_x = (a * x + b * y) / det
    rho_y = (-b * x + a * y) / det
    return np.stack([rho_x, rho_y, theta], axis=-1)


def se2_adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint (3, 3) of an SE(2) matrix in (x, y, theta) order, as ``gtsam.Pose2.AdjointMap``.

    ``T @ exp(xi) = exp(Ad(T) xi) @ T``.
    """
    c, s, x, y = T[0, 0], T[1, 0], T[0, 2], T[1, 2]
    return np.array([[c, -s, y], [s, c, -x], [0.0, 0.0, 1.0]])


def nonholonomic_step(T: np.ndarray, rear_axle_m: float = 0.0) -> np.ndarray:
    """Steps (..., 3, 3) with the lateral translation a wheeled vehicle's motion implies.

    A vehicle that rolls without side slip on an arc of constant curvature moves its
    rear-axle centre along the chord at half the heading change: over a step of yaw theta
    the rear axle travels ``c (cos theta/2, sin theta/2)``. A body origin ``rear_axle_m``
    metres ahead of the rear axle adds ``l (cos theta - 1, sin theta)``. Each step keeps its
    forward translation x and yaw theta; the chord c comes from x and the lateral
    translation is ``y = c sin(theta/2) + l sin theta``. For l = 0, ``y = x tan(theta/2)``.
    Steps with |theta| near pi (no chord) are returned unchanged.

    Args:
        T: (..., 3, 3) SE(2) steps T_ij in the body frame (x forward, y left).
        rear_axle_m: distance of the body origin ahead of the rear-axle centre, metres
            (0 for the simulator, whose body origin is the rear-axle centre).
    """
    T = np.array(T, dtype=np.float64)
    x, theta = T[..., 0, 2], np.arctan2(T[..., 1, 0], T[..., 0, 0])
    half = np.cos(theta / 2)
    ok = np.abs(half) > 1e-6
    chord = (x + rear_axle_m * (1 - np.cos(theta))) / np.where(ok, half, 1.0)
    T[..., 1, 2] = np.where(ok, chord * np.sin(theta / 2) + rear_axle_m * np.sin(theta), T[..., 1, 2])
    return T


def se2_to_se3(T: np.ndarray) -> np.ndarray:
    """Lift SE(2) matrices (..., 3, 3) to SE(3) (..., 4, 4) in the z = 0 plane."""
    T = np.asarray(T, dtype=np.float64)
    out = np.zeros((*T.shape[:-2], 4, 4))
    out[..., :2, :2] = T[..., :2, :2]
    out[..., :2, 3] = T[..., :2, 2]
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    return out


# --------------------------------------------------------------------------- SE(3)


def _hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices (..., 3, 3) of vectors (..., 3)."""
    W = np.zeros((*w.shape[:-1], 3, 3))
    W[..., 0, 1], W[..., 0, 2] = -w[..., 2], w[..., 1]
    W[..., 1, 0], W[..., 1, 2] = w[..., 2], -w[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -w[..., 1], w[..., 0]
    return W


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vectors (..., 3) -> rotation matrices (..., 3, 3)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    small = theta < 1e-6
    t = np.where(small, 1.0, theta)
    A = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    B = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    W = _hat(phi)
    return np.eye(3) + A * W + B * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3), angle in [0, pi]."""
    R = np.asarray(R, dtype=np.float64)
    batch_shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = np.sin(theta)
    small = theta < 1e-6
    near_pi = theta > np.pi - 1e-4
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    phi = scale[..., None] * vee
    # Near pi the antisymmetric part vanishes: take the axis from R + I instead.
    for k in np.nonzero(near_pi)[0]:
        Rk = R[k]
        M = (Rk + np.eye(3)) / 2.0
        col = int(np.argmax(np.diag(M)))
        axis = M[:, col] / np.sqrt(max(M[col, col], _SMALL))
        # Resolve the sign with the (small) antisymmetric part when it exists.
        if np.dot(axis, vee[k]) < 0:
            axis = -axis
        phi[k] = axis / np.linalg.norm(axis) * theta[k]
    return phi.reshape((*batch_shape, 3))


def euler_zyx(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (radians), the convention of NCLT and the RobotCar SDK.

    Broadcasts; returns (..., 3, 3).
    """
    r, p, y = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((*r.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sp, cp * sr, cp * cr
    return R


def zyx_angles(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) (N,) of rotations (N, 3, 3) with R = Rz(yaw) Ry(pitch) Rx(roll): inverts :func:`euler_zyx`."""
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return roll, pitch, yaw


def pitched(T_body_cam: np.ndarray, delta: float) -> np.ndarray:
    """``T_body_cam`` (4, 4) with the camera tilted by ``delta`` rad about the body y axis
    through the camera centre (positive = the camera looks further down)."""
    c, s = np.cos(delta), np.sin(delta)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    T = np.array(T_body_cam, dtype=np.float64)
    T[:3, :3] = Ry @ T[:3, :3]
    return T


def se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """SE(3) matrices from rotations (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of SE(3) matrices (..., 4, 4)."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    return se3(R_t, -np.einsum("...ij,...j->...i", R_t, T[..., :3, 3]))


def se3_compose(T_ab: np.ndarray, T_bc: np.ndarray) -> np.ndarray:
    """T_ac = T_ab @ T_bc for SE(3) matrices (broadcasting)."""
    return np.asarray(T_ab, dtype=np.float64) @ np.asarray(T_bc, dtype=np.float64)


def se3_relative(T_wi: np.ndarray, T_wj: np.ndarray) -> np.ndarray:
    """T_ij = inv(T_wi) @ T_wj."""
    return se3_inverse(T_wi) @ np.asarray(T_wj, dtype=np.float64)


def _so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    small = theta < 1e-5
    t = np.where(small, 1.0, theta)
    B = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    C = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (t - np.sin(t)) / t**3)
    W = _hat(phi)
    return np.eye(3) + B * W + C * (W @ W)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map, tangent (..., 6) ordered (rho, phi) -> (..., 4, 4)."""
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[..., :3], xi[..., 3:]
    t = np.einsum("...ij,...j->...i", _so3_left_jacobian(phi), rho)
    return se3(so3_exp(phi), t)


def se3_log(T: np.ndarray) -> np.ndarray:
    """Logarithm map (..., 4, 4) -> tangent (..., 6) ordered (rho, phi)."""
    T = np.asarray(T, dtype=np.float64)
    phi = so3_log(T[..., :3, :3])
    J = _so3_left_jacobian(phi)
    rho = np.linalg.solve(J, T[..., :3, 3][..., None])[..., 0]
    return np.concatenate([rho, phi], axis=-1)


def transform_points(T_ab: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """Apply T_ab (d+1, d+1) to points pts_b (N, d) -> pts_a (N, d), d = 2 or 3."""
    T_ab = np.asarray(T_ab, dtype=np.float64)
    pts_b = np.asarray(pts_b, dtype=np.float64)
    d = T_ab.shape[-1] - 1
    if pts_b.shape[-1] != d:
        raise ValueError(f"points have {pts_b.shape[-1]} coordinates, transform expects {d}")
    return pts_b @ T_ab[..., :d, :d].swapaxes(-1, -2) + T_ab[..., None, :d, d]


# ----------------------------------------------------------- frames and projection


def camera_to_body(T_wc: np.ndarray, T_body_cam: np.ndarray = T_BODY_CAM_FORWARD) -> np.ndarray:
    """Camera trajectory in a camera-axes world -> body trajectory in a body-axes world.

    KITTI-style ground truth gives ``T_wc(k)`` with the world equal to the first camera
    frame (x right, y down, z forward). We re-express it as body poses in the world
    ``W = body frame at a virtual time where the camera was the world frame``:
    ``T_Wb(k) = T_bc @ T_wc(k) @ inv(T_bc)``, so a camera trajectory starting at the
    identity gives a body trajectory starting at the identity, x forward, z up.

    Args:
        T_wc: (..., 4, 4) camera poses.
        T_body_cam: (4, 4) camera-to-body transform.
    Returns:
        (..., 4, 4) body poses.
    """
    T_bc = np.asarray(T_body_cam, dtype=np.float64)
    return T_bc @ np.asarray(T_wc, dtype=np.float64) @ se3_inverse(T_bc)


def body_from_camera_trajectory(T_wc: np.ndarray, T_body_cam: np.ndarray = T_BODY_CAM_FORWARD) -> np.ndarray:
    """SE(2) body trajectory (N, 3, 3) on the ground plane from camera poses (N, 4, 4)."""
    return se3_to_se2(camera_to_body(T_wc, T_body_cam))


def se3_to_se2(T: np.ndarray) -> np.ndarray:
    """Project SE(3) poses (..., 4, 4) (z up) onto the ground plane -> SE(2) (..., 3, 3).

    Keeps x, y and the yaw of the rotation's x axis (heading); drops z, roll and pitch.
    """
    T = np.asarray(T, dtype=np.float64)
    yaw = np.arctan2(T[..., 1, 0], T[..., 0, 0])
    return se2(T[..., 0, 3], T[..., 1, 3], yaw)


def ground_plane_frame(T: np.ndarray, height_std: float = 0.01, tilt_prior: float = 0.005) -> np.ndarray:
    """The levelled ground frame of a trajectory on flat ground: T_G0 (4, 4).

    ``T`` (N, 4, 4) are body poses in some world frame whose origin and axes need not be
    level (the simulator's world is the first body pose, tilted by that frame's pitch and
    roll and raised by its height jitter). When the body origin rides on a flat ground, its
    positions lie on a plane ``z = a + b x + c y`` up to the height jitter: the frame returned
    has that plane as ``z = 0``, its z axis along the plane's normal (the smallest rotation
    that takes the normal there) and the same heading for the world x axis, so ``T_G0 @ T``
    gives poses whose pitch, roll and height are relative to the ground.

    The slopes are a ridge fit: heights of std ``height_std`` (m) per pose and a zero-mean
    prior of std ``tilt_prior`` (rad) on the tilt, so a straight path, which leaves the tilt
    across it unknown, keeps that part of the world's own tilt. Raises ValueError without at
    least 3 finite poses.
    """
    T = np.asarray(T, dtype=np.float64)
    p = T[:, :3, 3]
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        raise ValueError(f"need at least 3 finite poses to fit the ground plane, got {len(p)}")
    A = np.column_stack([np.ones(len(p)), p[:, 0], p[:, 1]])
    ridge = np.diag([0.0, 1.0, 1.0]) * (height_std / tilt_prior) ** 2
    a, b, c = np.linalg.solve(A.T @ A + ridge, A.T @ p[:, 2])
    n = np.array([-b, -c, 1.0]) / np.sqrt(1.0 + b * b + c * c)
    axis = np.cross(n, [0.0, 0.0, 1.0])  # |axis| = sin of the tilt
    s = np.linalg.norm(axis)
    R = so3_exp(axis * (np.arctan2(s, n[2]) / s)) if s > 0 else np.eye(3)
    yaw = np.arctan2(R[1, 0], R[0, 0])  # heading of the world x axis after the tilt
    R = so3_exp(np.array([0.0, 0.0, -yaw])) @ R
    return se3(R, np.array([0.0, 0.0, -(R @ [0.0, 0.0, a])[2]]))


def path_length(T: np.ndarray) -> np.ndarray:
    """Cumulative path length (N,) of a trajectory of SE(2) or SE(3) poses (N, d+1, d+1)."""
    T = np.asarray(T, dtype=np.float64)
    d = T.shape[-1] - 1
    steps = np.linalg.norm(np.diff(T[:, :d, d], axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(steps)])
