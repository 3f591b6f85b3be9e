"""Body pitch and roll from a 3-axis gyro (for the network's levelled lift; rotation convention: docs/conventions.md).

Rotations are ``R_wb = Rz(yaw) Ry(pitch) Rx(roll)`` (the simulator's order,
:func:`bevfg.geometry.euler_zyx`; :func:`bevfg.geometry.zyx_angles` inverts it), body angular
velocity ``w`` with ``dR/dt = R [w]_x``. :func:`body_rates` differentiates a rotation
sequence into body rates; :func:`pitch_roll_from_gyro` integrates body rates back into
pitch and roll with the ZYX Euler-rate kinematics

    roll'  = w_x + tan(pitch) (sin(roll) w_y + cos(roll) w_z)
    pitch' = cos(roll) w_y - sin(roll) w_z

and an optional leak (a first-order high-pass, time constant ``tau_s``): a gyro bias then
makes a bounded, slowly varying offset (``bias * tau``) instead of a growing drift, and the
attitude is relative to the slowly varying mean, the road's grade. An offset common to a
step's two frames still scales the lifted ground (0.3 degrees is 3 % at 10 m), so
:func:`remove_rate_bias` first takes the bias out: pitch and roll stay bounded, so over a
long window their rates average to nearly nothing and the mean rate is the bias. (Not quite
in a sustained turn while pitched: the body x rate then has a mean ``-sin(pitch) yaw'``, which
the window takes for bias; a full circle per 20 s on a 3 % grade would be 0.002 rad/s.) The lift
is insensitive to an offset common to the two frames of a step and sensitive to the
difference (experiments/forward_motion/NOTES.md §11), which is what a gyro measures well.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BIAS_WINDOW_S",
    "LEAK_S",
    "body_rates",
    "frame_attitude_from_imu",
    "pitch_roll_from_gyro",
    "remove_rate_bias",
]

#: What the pipeline integrates with (experiments/diagnoses/attitude_sensitivity.md, "The pipeline's gyro
#: attitude"): the x and y rates less their mean over a centred 20 s window (a bounded pitch and
#: roll average to no rate, a gyro bias does not), then a 10 s leak.
LEAK_S = 10.0
BIAS_WINDOW_S = 20.0


def body_rates(t: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body angular velocity (N, 3), rad/s, of rotations R (N, 3, 3) sampled at times t (N,), N >= 2.

    Central differences ``vee(R_{k-1}^T R_{k+1}) / (t_{k+1} - t_{k-1})`` inside, one-sided at
    the ends (second order in the step for smooth motion).
    """
    t = np.asarray(t, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    if len(t) < 2 or R.shape != (len(t), 3, 3):
        raise ValueError(f"need N >= 2 times and (N, 3, 3) rotations, got {t.shape} and {R.shape}")
    lo = np.r_[0, np.arange(len(t) - 2), len(t) - 2]
    hi = np.r_[1, np.arange(2, len(t)), len(t) - 1]
    dR = np.einsum("nji,njk->nik", R[lo], R[hi])  # R_lo^T R_hi
    skew = 0.5 * (dR - np.transpose(dR, (0, 2, 1)))
    ang = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], -1)  # sin(angle) * axis
    s = np.linalg.norm(ang, axis=1, keepdims=True)
    scale = np.where(s > 1e-12, np.arcsin(np.clip(s, 0.0, 1.0)) / np.maximum(s, 1e-12), 1.0)
    return ang * scale / (t[hi] - t[lo])[:, None]


def pitch_roll_from_gyro(
    t: np.ndarray, gyro: np.ndarray, tau_s: float = np.inf, initial: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """Integrate body rates (N, 3) at times t (N,) into (pitch, roll) (N, 2), radians.

    ``tau_s``: the leak's time constant (inf: plain integration). ``initial``: (pitch, roll)
    at t[0]. Midpoint rule: the kinematics at the half-step state, with the mean of the two
    samples' rates.
    """
    t = np.asarray(t, dtype=np.float64)
    w = np.asarray(gyro, dtype=np.float64)
    if w.shape != (len(t), 3):
        raise ValueError(f"gyro must be (N, 3) for {len(t)} times, got {w.shape}")
    if not tau_s > 0:
        raise ValueError(f"tau_s must be positive (inf for no leak), got {tau_s}")

    def rate(p, r, wk):
        wx, wy, wz = wk
        return np.cos(r) * wy - np.sin(r) * wz - p / tau_s, wx + np.tan(p) * (
            np.sin(r) * wy + np.cos(r) * wz
        ) - r / tau_s

    out = np.empty((len(t), 2))
    p, r = initial
    out[0] = p, r
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        wk = 0.5 * (w[k] + w[k - 1])
        dp, dr = rate(p, r, wk)
        dp, dr = rate(p + 0.5 * dt * dp, r + 0.5 * dt * dr, wk)
        p, r = p + dt * dp, r + dt * dr
        out[k] = p, r
    return out


def remove_rate_bias(t: np.ndarray, gyro: np.ndarray, window_s: float, axes=(0, 1)) -> np.ndarray:
    """Body rates (N, 3) less, on ``axes``, their mean over a window of ``window_s`` centred on each sample.

    The window is cut at the ends of the log (never extended). Returns a new array.
    """
    t = np.asarray(t, dtype=np.float64)
    w = np.array(gyro, dtype=np.float64)
    if not window_s > 0:
        raise ValueError(f"window_s must be positive, got {window_s}")
    lo = np.searchsorted(t, t - window_s / 2)
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    for a in axes:
        c = np.concatenate([[0.0], np.cumsum(w[:, a])])
        w[:, a] -= (c[hi] - c[lo]) / (hi - lo)
    return w


def frame_attitude_from_imu(
    imu,
    stamps: np.ndarray,
    tau_s: float = LEAK_S,
    bias_window_s: float | None = BIAS_WINDOW_S,
    source: str = "IMU log",
) -> np.ndarray:
    """Pitch and roll (M, 2), radians, at frame times ``stamps`` (M,) from a three-axis :class:`ImuLog`.

    The x and y rates lose their bias (:func:`remove_rate_bias` over ``bias_window_s``; None:
    kept), the whole log is integrated once (:func:`pitch_roll_from_gyro`, leak ``tau_s``,
    starting level) and read at the stamps by linear interpolation. ``source`` names the log
    in errors.
    """
    from bevfg.errors import BevfgError

    if not imu.three_axis:
        raise BevfgError(
            f"{source}: has the z gyro only; the model needs gyro_x and gyro_y for the frames' pitch and roll"
        )
    stamps = np.asarray(stamps, dtype=np.float64)
    t = np.asarray(imu.t, dtype=np.float64)
    if len(t) < 2:
        raise BevfgError(f"{source}: needs at least 2 samples for the frames' pitch and roll, has {len(t)}")
    out = (stamps < t[0] - 1e-6) | (stamps > t[-1] + 1e-6)
    if out.any():
        k = int(np.argmax(out))
        raise BevfgError(
            f"{source}: covers [{t[0]:.3f}, {t[-1]:.3f}] s, but frames need the attitude at {stamps[k]:.3f} s "
            f"({int(out.sum())} frame(s) outside)"
        )
    w = imu.rates() if bias_window_s is None else remove_rate_bias(t, imu.rates(), bias_window_s)
    att = pitch_roll_from_gyro(t, w, tau_s=tau_s)
    return np.stack([np.interp(stamps, t, att[:, 0]), np.interp(stamps, t, att[:, 1])], axis=1)
