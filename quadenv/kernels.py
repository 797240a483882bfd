"""The actuator, written once: the joint PD law and the motor chain, compiled with numba.

Each formula is one numba function over typed records: 0-d numpy record arrays of the dtypes
``MOTOR_RECORD`` and ``GAIN_RECORD``, read by field name (named tuples would read the same
but cost ~3 us more per call in numba's argument dispatch, per tick). The same source
compiles for scalars, inside the control tick ``actuate_tick`` (the hot path of
``Quadruped.track``), and for numpy arrays of any broadcastable shapes, through the thin
entry points ``motor.friction_torque``, ``motor.current_limits``, ``motor.motor_current``,
``motor.joint_torque``, ``motor.measure_current`` and ``swing.pd_torque``.

Units: rad, rad/s, N*m, A. The chain, per joint::

    PD torque, clipped to +-limit                                      [pd_law]
      -> driver current, clipped to the driver and back-EMF limits     [driver_current]
      -> torque reaching the joint = k_t * N * i - friction(omega)     [delivered_torque]
      -> driver reading = i * relative + additive (noise drawn before) [driver_reading]
"""

from __future__ import annotations

import numpy as np
from numba import njit

MOTOR_RECORD = np.dtype([
    ("torque_per_amp", np.float64),  # N*m/A at the joint, k_t * N
    ("supply_voltage", np.float64),  # V
    ("resistance", np.float64),  # ohm
    ("current_limit", np.float64),  # A
    ("viscous_friction", np.float64),  # N*m*s/rad
    ("coulomb_friction", np.float64),  # N*m
    ("coulomb_smoothing", np.float64),  # rad/s
], align=True)
"""``motor.MotorParams`` as the compiled code reads it (``MotorParams.as_record()``)."""

GAIN_RECORD = np.dtype([
    ("kp", np.float64, (2,)),  # (hip, knee) stiffness, N*m/rad
    ("kd", np.float64, (2,)),  # (hip, knee) damping, N*m*s/rad
], align=True)
"""``swing.PDGains`` as the compiled code reads it (``PDGains.as_record()``)."""


def make_record(dtype: np.dtype, **fields: object) -> np.ndarray:
    """A 0-d, read-only record array of ``dtype`` with every field set by name."""
    if set(fields) != set(dtype.names):
        raise ValueError(f"record {dtype.names} needs exactly these fields, got {sorted(fields)}")
    record = np.zeros((), dtype)
    for name, value in fields.items():
        record[name] = value
    record.flags.writeable = False
    return record


@njit(cache=True)
def _clip(value, lower, upper):
    return np.minimum(np.maximum(value, lower), upper)


@njit(cache=True)
def pd_law(q_des, dq_des, q, dq, kp, kd, limit):
    """PD joint torque, N*m, clipped to +-``limit``."""
    return _clip(kp * (q_des - q) + kd * (dq_des - dq), -limit, limit)


@njit(cache=True)
def friction(omega, motor):
    """Joint-side friction opposing the motion at ``omega`` (rad/s), N*m: viscous plus
    tanh-smoothed Coulomb."""
    return motor.viscous_friction * omega + motor.coulomb_friction * np.tanh(
        omega / motor.coulomb_smoothing)


@njit(cache=True)
def current_bounds(omega, motor):
    """(lower, upper) achievable motor current at joint velocity ``omega`` (rad/s), A.

    The back-EMF k_e * N * omega (k_e = k_t in SI units) eats into the supply voltage, so the
    current available in the direction of motion shrinks with speed; both bounds are capped by
    the driver's limit.
    """
    back_emf = motor.torque_per_amp * omega
    limit = motor.current_limit
    upper = _clip((motor.supply_voltage - back_emf) / motor.resistance, -limit, limit)
    lower = _clip((-motor.supply_voltage - back_emf) / motor.resistance, -limit, limit)
    return lower, upper


@njit(cache=True)
def driver_current(torque, omega, motor):
    """Motor current (A) the driver delivers for a commanded joint torque (N*m) at ``omega``."""
    lower, upper = current_bounds(omega, motor)
    return _clip(torque / motor.torque_per_amp, lower, upper)


@njit(cache=True)
def delivered_torque(current, omega, motor):
    """Torque reaching the joint (what the simulator applies) for motor ``current`` (A), N*m."""
    return motor.torque_per_amp * current - friction(omega, motor)


@njit(cache=True)
def driver_reading(current, relative, additive):
    """The driver's noisy reading of ``current`` (A) for drawn noise (see ``motor.draw_noise``)."""
    return current * relative + additive


@njit(cache=True)
def actuate_tick(k, q, dq, q_des, dq_des, gains, torque_limit, motor, relative, additive,
                 commanded, current, applied, measured):
    """Tick ``k`` of a block of control ticks on all legs; block arrays (ticks, legs, 2).

    Reads row ``k`` of the encoder state ``q``, ``dq``, of the targets ``q_des``, ``dq_des``
    and of the drawn driver noise ``relative``, ``additive``, the 0-d records ``gains``
    (``GAIN_RECORD``) and ``motor`` (``MOTOR_RECORD``) and the per-joint ``torque_limit``
    (legs, 2) N*m; writes row ``k`` of ``commanded`` (PD torque, N*m), ``current`` (true, A),
    ``applied`` (N*m, what the simulator gets) and ``measured`` (A, the driver's reading).
    """
    gains, motor = gains[()], motor[()]
    for leg in range(q.shape[1]):
        for j in range(2):
            w = dq[k, leg, j]
            tau = pd_law(q_des[k, leg, j], dq_des[k, leg, j], q[k, leg, j], w, gains.kp[j],
                         gains.kd[j], torque_limit[leg, j])
            i = driver_current(tau, w, motor)
            commanded[k, leg, j] = tau
            current[k, leg, j] = i
            applied[k, leg, j] = delivered_torque(i, w, motor)
            measured[k, leg, j] = driver_reading(i, relative[k, leg, j], additive[k, leg, j])
