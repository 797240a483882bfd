"""Swing-leg trajectories in the leg plane and the joint PD controller that tracks them.

A swing moves the foot from start point A to end point B (leg plane, hip frame, m) along a
cubic Bezier curve lifted by a clearance height, timed with a minimum-jerk phase so that the
foot starts and ends at rest. Inverse kinematics gives the joint targets; the PD law runs at
the control rate (1 kHz, one PyBullet step per tick) and outputs joint torques (N*m); its
formula lives, compiled, in ``quadenv.kernels``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from estimator.kinematics import LegGeometry, inverse_kinematics, jacobian, jacobian_dot_qdot
from quadenv import gait_kernels, kernels


def minimum_jerk_phase(
    t: float | np.ndarray, duration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk phase s(t) in [0, 1] over ``duration`` s and its first two time
    derivatives (1/s, 1/s^2); at rest at both ends."""
    tau = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
    return s, ds, dds


@dataclass(frozen=True)
class SwingTrajectory:
    """A foot swing from ``start`` to ``end`` ((2,) or (legs, 2), m) over ``duration`` s.

    ``clearance`` (m, >= 0) is the apex height above the higher of the two end points.
    """

    start: np.ndarray
    end: np.ndarray
    clearance: float
    duration: float

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"swing duration must be > 0 s, got {self.duration}")
        if not self.clearance >= 0:
            raise ValueError(f"swing clearance must be >= 0 m, got {self.clearance}")
        if np.shape(self.start)[-1:] != (2,) or np.shape(self.end) != np.shape(self.start):
            raise ValueError("swing start and end must both have shape (..., 2) = (x, z)")

    def phase(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Minimum-jerk phase s(t) of this swing (see ``minimum_jerk_phase``)."""
        return minimum_jerk_phase(t, self.duration)

    def foot(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foot position (m), velocity (m/s) and acceleration (m/s^2) at time ``t`` (s)."""
        return bezier_swing(self.start, self.end, self.clearance, *self.phase(t))


def bezier_swing(
    start: np.ndarray,
    end: np.ndarray,
    clearance: float | np.ndarray,
    s: float | np.ndarray,
    ds: float | np.ndarray,
    dds: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot position (m), velocity (m/s), acceleration (m/s^2) on the swing A -> B, (..., 2).

    ``start``, ``end``: (..., 2) = (x, z) m; ``clearance`` (...) m: apex height above the
    higher end point; ``s`` in [0, 1] the phase with its time derivatives ``ds`` (1/s) and
    ``dds`` (1/s^2), each (..., 1) (a trailing axis, so they broadcast against (x, z)).
    """
    a = np.asarray(start, dtype=float)
    b = np.asarray(end, dtype=float)
    top = np.maximum(a[..., 1], b[..., 1]) + clearance
    # A cubic Bezier with both inner points at height c peaks at 0.75*c + 0.25*end height;
    # lifting them by 4/3 of the clearance puts the apex at the requested height.
    lift = 4.0 / 3.0 * (top - 0.5 * (a[..., 1] + b[..., 1]))
    up = np.stack([np.zeros_like(lift), lift], axis=-1)
    p0, p1, p2, p3 = a, a + up, b + up, b
    u = 1.0 - s
    pos = u**3 * p0 + 3 * u**2 * s * p1 + 3 * u * s**2 * p2 + s**3 * p3
    dpos = 3 * u**2 * (p1 - p0) + 6 * u * s * (p2 - p1) + 3 * s**2 * (p3 - p2)
    ddpos = 6 * u * (p2 - 2 * p1 + p0) + 6 * s * (p3 - 2 * p2 + p1)
    return pos, dpos * ds, ddpos * ds**2 + dpos * dds


def joint_targets(
    foot_pos: np.ndarray,
    foot_vel: np.ndarray,
    foot_acc: np.ndarray,
    geometry: LegGeometry,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint angles (rad), velocities (rad/s), accelerations (rad/s^2) for a foot motion.

    All arrays (..., 2), broadcast against each other. IK for the angles (the knee-forward
    branch of ``estimator.kinematics.inverse_kinematics``), the Jacobian for the rates;
    compiled (``gait_kernels.leg_targets``), bit-identical to those numpy formulas. A
    target out of the leg's reach raises ValueError.
    """
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                   for x in (foot_pos, foot_vel, foot_acc)))
    shape = arrays[0].shape
    if shape[-1:] != (2,):
        raise ValueError(f"foot position, velocity and acceleration must be (..., 2) = (x, z);"
                         f" got shapes {[np.shape(x) for x in (foot_pos, foot_vel, foot_acc)]}")
    foot, vel, acc = (np.ascontiguousarray(x).reshape(-1, 2) for x in arrays)
    q, dq, ddq = np.empty_like(foot), np.empty_like(foot), np.empty_like(foot)
    worst = gait_kernels.leg_targets(foot, vel, acc, geometry.link1, geometry.link2, q, dq,
                                     ddq)
    if worst >= 0.0:
        raise out_of_reach(worst, geometry)
    return q.reshape(shape), dq.reshape(shape), ddq.reshape(shape)


def joint_targets_reference(
    foot_pos: np.ndarray,
    foot_vel: np.ndarray,
    foot_acc: np.ndarray,
    geometry: LegGeometry,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``joint_targets`` in numpy array operations (``estimator.kinematics``): the reference
    the compiled path is tested and benchmarked against."""
    q = inverse_kinematics(foot_pos, geometry)
    jac = jacobian(q, geometry)
    # Explicit 2x2 inverse: batched np.linalg.solve costs more than the rest of the gait.
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    inv = np.stack([np.stack([jac[..., 1, 1], -jac[..., 0, 1]], -1),
                    np.stack([-jac[..., 1, 0], jac[..., 0, 0]], -1)], -2) / det[..., None, None]
    dq = np.einsum("...ij,...j->...i", inv, foot_vel)
    ddq = np.einsum("...ij,...j->...i", inv, foot_acc - jacobian_dot_qdot(q, dq, geometry))
    return q, dq, ddq


def out_of_reach(squared_distance: float, geometry: LegGeometry) -> ValueError:
    """The error for a foot target ``squared_distance`` (m^2) from the hip, out of reach."""
    return ValueError(
        f"foot target out of reach: distance {np.sqrt(squared_distance):.4f} m from the hip, "
        f"the leg reaches {abs(geometry.link1 - geometry.link2):.3f}.."
        f"{geometry.link1 + geometry.link2:.3f} m; move the swing end points closer to the hip")


@dataclass(frozen=True)
class PDGains:
    """Joint PD gains per (hip, knee): stiffness N*m/rad and damping N*m*s/rad."""

    kp: tuple[float, float] = (80.0, 60.0)
    kd: tuple[float, float] = (2.0, 1.2)

    def __post_init__(self) -> None:
        if len(self.kp) != 2 or len(self.kd) != 2:
            raise ValueError(f"PDGains.kp and kd need 2 values (hip, knee), got {self.kp}, "
                             f"{self.kd}")

    def as_record(self) -> np.ndarray:
        """These gains as the 0-d, read-only record (``kernels.GAIN_RECORD``) the compiled
        control tick reads."""
        return _gain_record(self)


@functools.lru_cache(maxsize=256)
def _gain_record(gains: PDGains) -> np.ndarray:
    return kernels.make_record(kernels.GAIN_RECORD, kp=gains.kp, kd=gains.kd)


def pd_torque(
    q_des: np.ndarray,
    dq_des: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    gains: PDGains = PDGains(),
    torque_limit: np.ndarray | float = np.inf,
) -> np.ndarray:
    """PD joint torque (..., 2), N*m, clipped to +-``torque_limit`` (``kernels.pd_law``)."""
    values = [np.asarray(x, dtype=float) for x in (q_des, dq_des, q, dq, gains.kp, gains.kd)]
    return kernels.pd_law(*values, np.asarray(torque_limit, dtype=float))
