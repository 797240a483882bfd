"""Impact mapping: eq. 9 (dead-banded torque gap), eq. 10 (lever arms), the foot force."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.impact import (
    collision_detected,
    foot_force,
    foot_force_std,
    lever_arm_force,
    torque_diff,
    torque_excess,
)
from estimator.kinematics import LegGeometry, jacobian


def regular_q(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Joint angles away from the straight-leg singularity (knee 0.2..2.8 rad)."""
    return np.stack([rng.uniform(-1.5, 1.5, shape), rng.uniform(0.2, 2.8, shape)], axis=-1)


def test_torque_diff_known_answer() -> None:
    t_f, t_p, thr = np.array([0.05, -0.02]), np.array([0.01, 0.0]), np.array([0.01, 0.01])
    np.testing.assert_allclose(torque_diff(t_f, t_p, thr), [0.03, 0.01], atol=1e-15)
    np.testing.assert_allclose(torque_excess(t_f, t_p, thr), [0.03, -0.01], atol=1e-15)


def test_torque_diff_dead_band_and_batching() -> None:
    thr = np.array([0.01, 0.02])
    t_p = np.zeros((3, 2))
    t_f = np.array([[0.005, -0.015], [-0.011, 0.021], [0.01, -0.02]])
    np.testing.assert_allclose(torque_diff(t_f, t_p, thr),
                               [[0.0, 0.0], [0.001, 0.001], [0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(torque_excess(t_f, t_p, thr),
                               [[0.0, 0.0], [-0.001, 0.001], [0.0, 0.0]], atol=1e-15)
    # Symmetric in the sign of the gap; a zero threshold gives |T_f - T_p|.
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 4, 2)), rng.normal(size=(5, 4, 2))
    np.testing.assert_array_equal(torque_diff(a, b, thr), torque_diff(b, a, thr))
    np.testing.assert_allclose(torque_diff(a, b, np.zeros(2)), np.abs(a - b), rtol=1e-15)
    assert np.all(torque_diff(a, b, thr) >= 0)
    np.testing.assert_allclose(np.abs(torque_excess(a, b, thr)), torque_diff(a, b, thr))


def test_lever_arm_force_divides_by_the_links() -> None:
    np.testing.assert_allclose(lever_arm_force(np.array([0.03, 0.01])), [0.12, 0.04],
                               rtol=1e-12)
    geom = LegGeometry(link1=0.2, link2=0.4)
    np.testing.assert_allclose(lever_arm_force(np.array([[0.03, 0.01], [1.0, 2.0]]), geom),
                               [[0.15, 0.025], [5.0, 5.0]], rtol=1e-12)


def test_collision_detected() -> None:
    force = np.array([[0.0, 0.0], [0.0, 1e-12], [3.0, 0.0], [2.0, 5.0]])
    np.testing.assert_array_equal(collision_detected(force), [False, True, True, True])
    assert collision_detected(np.zeros(2)).shape == ()
    assert not collision_detected(np.zeros(2))
    assert collision_detected(np.zeros((8, 4, 2))).shape == (8, 4)
    # Through eq. 9: a gap inside the dead band is no collision.
    thr = np.array([0.01, 0.01])
    inside = lever_arm_force(torque_diff(np.array([0.009, -0.0099]), np.zeros(2), thr))
    outside = lever_arm_force(torque_diff(np.array([0.009, -0.0101]), np.zeros(2), thr))
    assert not collision_detected(inside) and collision_detected(outside)


def test_foot_force_recovers_a_known_force_batched() -> None:
    rng = np.random.default_rng(1)
    shape = (64, 4)  # (envs, legs)
    q = regular_q(rng, shape)
    f = rng.normal(0.0, 50.0, shape + (2,))  # N, (x, z) in the leg plane
    jac = jacobian(q)
    d_t = -np.einsum("...ji,...j->...i", jac, f)  # -J^T f: the motors' surplus torque
    recovered = foot_force(q, d_t)
    assert recovered.shape == shape + (2,)
    np.testing.assert_allclose(recovered, f, rtol=0, atol=1e-9)
    # Single leg, and a non-default geometry.
    np.testing.assert_allclose(foot_force(q[3, 1], d_t[3, 1]), f[3, 1], atol=1e-9)
    geom = LegGeometry(link1=0.2, link2=0.3)
    d_t = -np.einsum("...ji,...j->...i", jacobian(q, geom), f)
    np.testing.assert_allclose(foot_force(q, d_t, geom), f, rtol=0, atol=1e-9)


def test_foot_force_physical_direction() -> None:
    """Thigh forward-horizontal, shank down: the foot is under the knee, 0.25 m in front."""
    q = np.array([-np.pi / 2, np.pi / 2])
    up = np.array([0.0, 40.0])  # the ground pushes the foot up
    d_t = -jacobian(q).T @ up
    # Holding a foot 0.25 m in front of the hip against 40 N up takes +10 N*m at the hip.
    np.testing.assert_allclose(d_t, [10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(foot_force(q, d_t), up, atol=1e-9)


@pytest.mark.parametrize("q", [(0.0, 0.0), (0.7, 0.0), (-0.3, 1e-5), (0.2, -1e-4)])
def test_foot_force_singular_straight_leg_is_zero(q) -> None:
    d_t = np.array([1.5, -0.7])
    with np.errstate(all="raise"):  # no division by ~0 anywhere
        force = foot_force(np.array(q), d_t)
    assert np.all(np.isfinite(force))
    np.testing.assert_array_equal(force, [0.0, 0.0])


def test_foot_force_mixed_singular_batch() -> None:
    rng = np.random.default_rng(2)
    q = regular_q(rng, (5, 4))
    q[1, 2] = (0.0, 0.0)
    q[4, 0] = (1.0, 0.0)
    f = rng.normal(0, 10, (5, 4, 2))
    d_t = -np.einsum("...ji,...j->...i", jacobian(q), f)
    out = foot_force(q, d_t)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[1, 2], 0.0)
    np.testing.assert_array_equal(out[4, 0], 0.0)
    regular = np.ones((5, 4), bool)
    regular[1, 2] = regular[4, 0] = False
    np.testing.assert_allclose(out[regular], f[regular], atol=1e-9)
    # Zero torque gap, zero force.
    np.testing.assert_array_equal(foot_force(q, np.zeros((5, 4, 2))), 0.0)


def test_foot_force_std_matches_sampled_torque_noise() -> None:
    """Torque noise with covariance C maps through foot_force to the predicted spread."""
    rng = np.random.default_rng(4)
    q = regular_q(rng, (3,))
    sigma = rng.uniform(0.05, 0.5, (3, 2))
    cov = np.zeros((3, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sigma[:, 0] ** 2, sigma[:, 1] ** 2
    samples = rng.normal(0.0, 1.0, (200_000, 3, 2)) * sigma
    sampled = foot_force(q, samples).std(axis=0)
    np.testing.assert_allclose(foot_force_std(q, cov), sampled, rtol=0.01)
    straight = foot_force_std(np.array([0.3, 0.0]), cov[0])
    np.testing.assert_array_equal(straight, [0.0, 0.0])
