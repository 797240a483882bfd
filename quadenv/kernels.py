"""One control tick's PD law and motor chain compiled with numba (the walking env's hot path).

The same computation as ``gait.pd_torque`` followed by ``motor.motor_current``,
``motor.joint_torque`` and ``motor.measure_current`` (a test holds them equal), with the
driver noise drawn beforehand (``motor.draw_noise``). It exists because the numpy path costs
~40 us per tick in dispatch, about as much as PyBullet's physics step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadenv.gait import PDGains
from quadenv.motor import MotorParams

# Entries of the constant vector built by ``actuator_constants``.
C_TPA, C_VOLT, C_RES, C_ILIM, C_VISC, C_COUL, C_SMOOTH = 0, 1, 2, 3, 4, 5, 6
N_CONSTANTS = 7


def actuator_constants(motor: MotorParams) -> np.ndarray:
    """The motor constants as the flat vector the kernel reads."""
    return np.array([motor.torque_per_amp, motor.supply_voltage, motor.resistance,
                     motor.current_limit, motor.viscous_friction, motor.coulomb_friction,
                     motor.coulomb_smoothing])


def gain_arrays(gains: PDGains) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd) as (2,) arrays = (hip, knee)."""
    return np.asarray(gains.kp, dtype=float), np.asarray(gains.kd, dtype=float)


@njit(cache=True)
def actuate_tick(q, dq, q_des, dq_des, kp, kd, torque_limit, constants, relative, additive,
                 applied, current, measured):
    """PD torque -> driver current -> joint torque and the noisy reading, all (4, 2).

    Writes ``applied`` (N*m, what the simulator gets), ``current`` (A, true) and ``measured``
    (A, the driver's reading) in place.
    """
    tpa, volt, res, ilim = constants[C_TPA], constants[C_VOLT], constants[C_RES], constants[C_ILIM]
    visc, coul, smooth = constants[C_VISC], constants[C_COUL], constants[C_SMOOTH]
    for leg in range(q.shape[0]):
        for j in range(2):
            w = dq[leg, j]
            tau = kp[j] * (q_des[leg, j] - q[leg, j]) + kd[j] * (dq_des[leg, j] - w)
            tau = min(max(tau, -torque_limit[leg, j]), torque_limit[leg, j])
            back_emf = tpa * w
            upper = min(max((volt - back_emf) / res, -ilim), ilim)
            lower = min(max((-volt - back_emf) / res, -ilim), ilim)
            i = min(max(tau / tpa, lower), upper)
            current[leg, j] = i
            applied[leg, j] = tpa * i - (visc * w + coul * np.tanh(w / smooth))
            measured[leg, j] = i * relative[leg, j] + additive[leg, j]
