"""Swing trajectory and PD tracking."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.kinematics import LegGeometry, forward_kinematics, jacobian
from quadenv.swing import PDGains, SwingTrajectory, joint_targets, pd_torque

A, B = np.array([0.10, -0.40]), np.array([-0.08, -0.38])


def test_swing_starts_and_ends_at_rest_at_its_end_points() -> None:
    traj = SwingTrajectory(A, B, clearance=0.06, duration=0.4)
    for t, point in ((0.0, A), (0.4, B)):
        pos, vel, acc = traj.foot(t)
        np.testing.assert_allclose(pos, point, atol=1e-12)
        np.testing.assert_allclose(vel, 0.0, atol=1e-12)
        np.testing.assert_allclose(acc, 0.0, atol=1e-9)


def test_apex_is_the_clearance_above_equal_height_end_points() -> None:
    traj = SwingTrajectory(A, np.array([-0.1, -0.40]), clearance=0.07, duration=0.3)
    z = traj.foot(np.linspace(0, 0.3, 3001)[:, None])[0][:, 1]
    assert z.max() == pytest.approx(-0.40 + 0.07, abs=1e-6)


def test_velocity_and_acceleration_are_time_derivatives() -> None:
    traj = SwingTrajectory(A, B, clearance=0.05, duration=0.35)
    t = np.linspace(0.01, 0.34, 50)[:, None]
    h = 1e-6
    pos = lambda tt: traj.foot(tt)[0]  # noqa: E731
    vel = lambda tt: traj.foot(tt)[1]  # noqa: E731
    np.testing.assert_allclose(traj.foot(t)[1], (pos(t + h) - pos(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(traj.foot(t)[2], (vel(t + h) - vel(t - h)) / (2 * h), atol=1e-4)


def test_joint_targets_reproduce_the_foot_motion() -> None:
    geom = LegGeometry()
    traj = SwingTrajectory(A, B, clearance=0.05, duration=0.35)
    pos, vel, acc = traj.foot(np.linspace(0, 0.35, 30)[:, None])
    q, dq, _ = joint_targets(pos, vel, acc, geom)
    np.testing.assert_allclose(forward_kinematics(q, geom), pos, atol=1e-9)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", jacobian(q, geom), dq), vel, atol=1e-9)


def test_invalid_swing_raises() -> None:
    with pytest.raises(ValueError, match="duration"):
        SwingTrajectory(A, B, clearance=0.05, duration=0.0)
    with pytest.raises(ValueError, match="clearance"):
        SwingTrajectory(A, B, clearance=-0.01, duration=0.3)


def test_pd_torque_is_clipped() -> None:
    tau = pd_torque(np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2), PDGains(), 18.0)
    np.testing.assert_allclose(tau, [18.0, 18.0])


def test_pd_tracks_a_swing_in_pybullet(hung_robot) -> None:
    robot = hung_robot
    traj = SwingTrajectory(np.tile(A, (4, 1)), np.tile(B, (4, 1)), 0.06, 0.4)
    q0, _, _ = joint_targets(*traj.foot(0.0), robot.geometry)
    robot.reset_joints(q0)
    errors, currents = [], []
    for tick in range(400):
        q_des, dq_des, _ = joint_targets(*traj.foot(tick * 1e-3), robot.geometry)
        record = robot.track(q_des[None], dq_des[None])  # a block of one tick
        errors.append(np.abs(robot.foot_positions() - traj.foot((tick + 1) * 1e-3)[0]).max())
        currents.append(np.abs(record.current).max())
    assert max(errors) < 0.02, f"foot tracking error {max(errors) * 1e3:.1f} mm"
    assert 0.3 < max(currents) < 10.0, "swing currents should be in the few-amp range"
