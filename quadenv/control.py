"""One control tick: read the encoders, PD torque through the motor model, one physics step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadenv.gait import PDGains, pd_torque
from quadenv.robot import MotorReading, Quadruped


@dataclass(frozen=True)
class TickRecord:
    """State at the start of a tick and what the drivers reported during it, each (4, 2).

    ``q`` (rad) and ``dq`` (rad/s) are the encoder readings the torque command was computed
    from; ``reading`` holds the currents (A) and torques (N*m) of that command.
    """

    q: np.ndarray
    dq: np.ndarray
    reading: MotorReading


def control_tick(
    robot: Quadruped, q_des: np.ndarray, dq_des: np.ndarray, gains: PDGains = PDGains()
) -> TickRecord:
    """Run one PD control tick on all legs and advance the physics by one time step."""
    q, dq = robot.joint_state()
    torque = pd_torque(q_des, dq_des, q, dq, gains, robot.torque_limit)
    reading = robot.actuate(torque)
    robot.scene.step()
    return TickRecord(q=q, dq=dq, reading=reading)
