"""Leg kinematics: known answers, round trips, finite differences, and PyBullet's link states."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.kinematics import (
    LegGeometry,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    jacobian_dot_qdot,
    knee_position,
)

GEOM = LegGeometry()


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(0.1, 2.7, n)])


def test_known_poses() -> None:
    np.testing.assert_allclose(forward_kinematics(np.zeros(2)), [0.0, -0.5], atol=1e-12)
    # Thigh forward-horizontal, shank straight down: knee at (0.25, 0), foot at (0.25, -0.25).
    np.testing.assert_allclose(forward_kinematics([-np.pi / 2, np.pi / 2]), [0.25, -0.25],
                               atol=1e-12)
    np.testing.assert_allclose(knee_position([-np.pi / 2, 0.3]), [0.25, 0.0], atol=1e-12)


def test_ik_fk_round_trip(rng) -> None:
    q = random_q(rng, 2000)
    np.testing.assert_allclose(inverse_kinematics(forward_kinematics(q)), q, atol=1e-9)


def test_fk_ik_round_trip_and_knee_branch(rng) -> None:
    feet = np.column_stack([rng.uniform(-0.3, 0.3, 1000), rng.uniform(-0.48, -0.1, 1000)])
    feet = feet[np.hypot(*feet.T) < 0.49]
    q = inverse_kinematics(feet)
    assert np.all(q[:, 1] >= 0.0), "IK must return the knee-forward branch (theta_knee >= 0)"
    np.testing.assert_allclose(forward_kinematics(q), feet, atol=1e-9)


def test_ik_out_of_reach_raises() -> None:
    with pytest.raises(ValueError, match="out of reach"):
        inverse_kinematics(np.array([0.0, -0.6]))
    clamped = inverse_kinematics(np.array([0.0, -0.6]), strict=False)
    np.testing.assert_allclose(clamped, [0.0, 0.0], atol=1e-7)


def test_shape_errors_name_the_expected_shape() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        forward_kinematics(np.zeros(3))


def test_jacobian_matches_finite_differences(rng) -> None:
    q = random_q(rng, 200)
    eps = 1e-6
    numeric = np.stack(
        [(forward_kinematics(q + eps * e) - forward_kinematics(q - eps * e)) / (2 * eps)
         for e in np.eye(2)],
        axis=-1,
    )
    np.testing.assert_allclose(jacobian(q), numeric, atol=1e-8)


def test_jacobian_dot_matches_finite_differences(rng) -> None:
    q, dq = random_q(rng, 200), rng.normal(0, 3, (200, 2))
    h = 1e-6
    # d/dt (J(q) dq) at constant dq equals J'(q, dq) dq.
    jdq = lambda qq: np.einsum("nij,nj->ni", jacobian(qq), dq)  # noqa: E731
    numeric = (jdq(q + h * dq) - jdq(q - h * dq)) / (2 * h)
    np.testing.assert_allclose(jacobian_dot_qdot(q, dq), numeric, atol=1e-6)


def test_batched_over_envs_and_legs(rng) -> None:
    q = random_q(rng, 24).reshape(6, 4, 2)
    assert forward_kinematics(q).shape == (6, 4, 2)
    assert jacobian(q).shape == (6, 4, 2, 2)
    np.testing.assert_allclose(forward_kinematics(q)[2, 3], forward_kinematics(q[2, 3]))


def test_fk_matches_pybullet_link_states(hung_robot, rng) -> None:
    robot = hung_robot
    assert robot.geometry == GEOM, "URDF link lengths differ from the kinematics defaults"
    for _ in range(20):
        q = np.column_stack([rng.uniform(-1.5, 1.5, 4), rng.uniform(0.1, 2.7, 4)])
        robot.reset_joints(q)
        error = np.abs(robot.foot_positions() - forward_kinematics(q, robot.geometry))
        assert error.max() < 1e-3, f"FK disagrees with PyBullet by {error.max() * 1e3:.3f} mm"
