"""The compiled PD + motor tick equals the numpy reference chain; the robot's block runner
reproduces the step-by-step control loop."""

from __future__ import annotations

import numpy as np

from quadenv import _actuator
from quadenv.control import control_tick
from quadenv.gait import PDGains, pd_torque
from quadenv.motor import DriverNoise, MotorParams, draw_noise, joint_torque, motor_current
from quadenv.robot import Quadruped, Scene


def test_kernel_equals_the_numpy_chain() -> None:
    rng = np.random.default_rng(0)
    motor, gains = MotorParams(), PDGains()
    limit = np.full((4, 2), 18.0)
    for _ in range(200):
        q, dq = rng.normal(0, 1, (4, 2)), rng.normal(0, 30, (4, 2))  # saturates sometimes
        q_des, dq_des = rng.normal(0, 1, (4, 2)), rng.normal(0, 5, (4, 2))
        relative, additive = draw_noise(DriverNoise(), rng, (4, 2))
        out = [np.empty((4, 2)) for _ in range(3)]
        _actuator.actuate_tick(q, dq, q_des, dq_des, *_actuator.gain_arrays(gains), limit,
                               _actuator.actuator_constants(motor), relative, additive, *out)
        applied, current, measured = out
        tau = pd_torque(q_des, dq_des, q, dq, gains, limit)
        expected_current = motor_current(tau, dq, motor)
        np.testing.assert_allclose(current, expected_current, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(applied, joint_torque(expected_current, dq, motor),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(measured, expected_current * relative + additive,
                                   rtol=1e-12, atol=1e-12)


def test_track_reproduces_control_tick_on_the_ground() -> None:
    """Same commands, same physics: the fast loop and the reference loop stay together."""
    noise = DriverNoise(kind="none", floor_std=0.0)
    rng = np.random.default_rng(1)
    q_des = np.tile([0.2, 1.2], (4, 1)) + rng.normal(0, 0.1, (300, 4, 2))
    dq_des = np.zeros((300, 4, 2))
    runs = []
    for fast in (True, False):
        with Scene() as scene:
            scene.add_ground()
            robot = Quadruped(scene, np.random.default_rng(2), base_position=(0, 0, 0.45),
                              noise=noise)
            if fast:
                record = robot.track(q_des, dq_des)
                runs.append((record.q, record.measured_current, robot.base_pose()[0]))
            else:
                ticks = [control_tick(robot, a, b) for a, b in zip(q_des, dq_des, strict=True)]
                runs.append((np.array([t.q for t in ticks]),
                             np.array([t.reading.measured_current for t in ticks]),
                             robot.base_pose()[0]))
    for fast, slow in zip(*runs, strict=True):
        np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-9)
