"""The moving body as the torque model sees it: per-leg features from the base IMU.

A swing leg hangs from a hip that accelerates and rotates with the body. In the body frame
its dynamics are those of a leg on a fixed base under an effective gravity equal to minus
the hip's specific force, plus the Euler and centrifugal terms of the body's pitch motion
(both joint axes are the body's y axis). A hung robot sees none of this, which is why a
model learned on it false-alarms on a walking robot (docs/estimator.md, "The moving body").

From one IMU at the base (gyro omega (3,) rad/s and accelerometer specific force f (3,)
m/s^2, body frame) and each hip's offset r (body frame, m), rigid-body kinematics give the
specific force at the hip:

    f_hip = f + alpha x r + omega x (omega x r),   alpha = (omega[k] - omega[k-n]) / (n dt)

with the angular acceleration differenced over ``ALPHA_WINDOW_S`` = 4 ms (n = 4 ticks at
1 kHz, ``alpha_window``): over one tick a
gyro's white noise (0.005 rad/s) would put 7 rad/s^2 of noise on alpha and 1.5 m/s^2 on
f_hip; over four, a quarter of that, for 1.5 ms of lag.

Each leg gets ``BODY_FEATURES`` (the leg-plane components, x forward and z up):

=================  =========  ===============================================
name               unit       meaning
=================  =========  ===============================================
hip_force_x        m/s^2      f_hip along the body's x (forward)
hip_force_z        m/s^2      f_hip along the body's z (up); +9.81 at rest
pitch_rate         rad/s      omega_y
pitch_accel        rad/s^2    alpha_y
=================  =========  ===============================================

A hung (fixed) robot reads (0, 9.81, 0, 0) up to the IMU's noise and bias. One function
serves the env, the collectors and a real robot's logs; its loop is compiled
(``estimator.kernels.body_features``; ``leg_body_features_reference`` is the numpy form).
"""

from __future__ import annotations

import numpy as np

from estimator import kernels

BODY_FEATURES: tuple[str, ...] = ("hip_force_x", "hip_force_z", "pitch_rate", "pitch_accel")
N_BODY_FEATURES = len(BODY_FEATURES)
REST_FEATURES = np.array([0.0, 9.81, 0.0, 0.0])  # a level body at rest
ALPHA_WINDOW = 4  # ticks at 1 kHz the angular acceleration is differenced over
ALPHA_WINDOW_S = 0.004  # s: the same window at any sample rate (``alpha_window``)


def alpha_window(dt: float) -> int:
    """Ticks of ``ALPHA_WINDOW_S`` at sample period ``dt`` s (4 at 1 kHz, 2 at 500 Hz)."""
    return max(1, int(round(ALPHA_WINDOW_S / dt)))


def leg_body_features(
    gyro: np.ndarray,
    accel: np.ndarray,
    hip_offsets: np.ndarray,
    dt: float,
    previous_gyro: np.ndarray | None = None,
) -> np.ndarray:
    """Per-leg body features over a block of IMU readings.

    Args:
        gyro: body rates, (T, 3) rad/s, body frame.
        accel: specific force, (T, 3) m/s^2, body frame (a resting body reads +g up).
        hip_offsets: hip positions relative to the IMU, (legs, 3) m, body frame.
        dt: sample period, s.
        previous_gyro: the n = ``alpha_window(dt)`` gyro readings before the block's first,
            oldest first, (n, 3) rad/s (``gyro_history`` of the previous block); None
            repeats the first reading (zero angular acceleration at the start).

    Returns:
        (T, legs, 4) in the order of ``BODY_FEATURES``.
    """
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    r = np.asarray(hip_offsets, dtype=float)
    if gyro.ndim != 2 or gyro.shape[1] != 3 or accel.shape != gyro.shape:
        raise ValueError(f"gyro and accel must both be (ticks, 3) in the body frame; got "
                         f"{gyro.shape} and {accel.shape}")
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f"hip_offsets must be (legs, 3) m, got {r.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    window = alpha_window(dt)
    if previous_gyro is None:
        before = np.repeat(gyro[:1], window, axis=0)
    else:
        before = np.asarray(previous_gyro, dtype=float)
        if before.shape != (window, 3):
            raise ValueError(f"previous_gyro must be the last {window} readings at dt = "
                             f"{dt:g} s, ({window}, 3) rad/s, got {before.shape}")
    out = np.empty((gyro.shape[0], r.shape[0], N_BODY_FEATURES))
    kernels.body_features(gyro, accel, r, np.ascontiguousarray(before), window * dt, out)
    return out


def leg_body_features_reference(gyro: np.ndarray, accel: np.ndarray, hip_offsets: np.ndarray,
                                dt: float, previous_gyro: np.ndarray | None = None
                                ) -> np.ndarray:
    """``leg_body_features`` in numpy array operations (no argument checks): the formula
    as written down, the reference its compiled kernel is tested against."""
    gyro, accel, r = (np.asarray(x, dtype=float) for x in (gyro, accel, hip_offsets))
    n = alpha_window(dt)
    before = (np.repeat(gyro[:1], n, axis=0) if previous_gyro is None
              else np.asarray(previous_gyro, dtype=float))
    padded = np.concatenate([before, gyro])
    alpha = (padded[n:] - padded[:-n]) / (n * dt)  # (T, 3)
    wx, wy, wz = (gyro[:, i, None] for i in range(3))  # (T, 1)
    ax, ay, az = (alpha[:, i, None] for i in range(3))
    rx, ry, rz = r[None, :, 0], r[None, :, 1], r[None, :, 2]  # (1, legs)
    cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx  # omega x r
    out = np.empty((gyro.shape[0], r.shape[0], N_BODY_FEATURES))
    out[..., 0] = accel[:, 0, None] + ay * rz - az * ry + wy * cz - wz * cy
    out[..., 1] = accel[:, 2, None] + ax * ry - ay * rx + wx * cy - wy * cx
    out[..., 2] = wy
    out[..., 3] = ay
    return out


class BodyFeatureStream:
    """``leg_body_features`` over consecutive blocks of one IMU stream: keeps the gyro
    history between blocks (what the env, the collectors and the scenarios each did)."""

    def __init__(self, hip_offsets: np.ndarray, dt: float) -> None:
        self.hip_offsets, self.dt = np.asarray(hip_offsets, dtype=float), float(dt)
        self.history: np.ndarray | None = None

    def reset(self) -> None:
        self.history = None

    def __call__(self, gyro: np.ndarray, accel: np.ndarray) -> np.ndarray:
        """The block's features (T, legs, 4); the next call continues after it."""
        out = leg_body_features(gyro, accel, self.hip_offsets, self.dt, self.history)
        self.history = gyro_history(self.history, gyro, alpha_window(self.dt))
        return out


def gyro_history(previous: np.ndarray | None, gyro: np.ndarray,
                 window: int = ALPHA_WINDOW) -> np.ndarray:
    """The last ``window`` gyro readings after a block ``gyro`` (T, 3), for the next call's
    ``previous_gyro`` (``alpha_window(dt)`` of them); ``previous`` the history before the
    block (None: the block's first reading repeated)."""
    gyro = np.asarray(gyro, dtype=float)
    if gyro.shape[0] >= window:  # the block alone fills the window: no join needed
        return gyro[-window:].copy()
    before = np.repeat(gyro[:1], window, axis=0) if previous is None else previous
    return np.concatenate([before, gyro])[-window:].copy()


def resting_features(n_ticks: int, n_legs: int = 4) -> np.ndarray:
    """Features of a level body at rest (a hung robot with an ideal IMU): (T, legs, 4)."""
    return np.broadcast_to(REST_FEATURES, (n_ticks, n_legs, N_BODY_FEATURES)).copy()
