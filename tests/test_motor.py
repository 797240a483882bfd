"""Motor and driver model: unit round trips, friction, back-EMF limits, noise statistics."""

from __future__ import annotations

import numpy as np
import pytest

from quadenv.motor import (
    DriverNoise,
    MotorParams,
    current_limits,
    current_to_torque,
    friction_torque,
    joint_torque,
    measure_current,
    motor_current,
    torque_to_current,
)

P = MotorParams()


def test_torque_current_round_trip(rng) -> None:
    tau = rng.normal(0, 5, (100, 4, 2))
    np.testing.assert_allclose(current_to_torque(torque_to_current(tau, P), P), tau, rtol=1e-12)
    assert P.torque_per_amp == pytest.approx(0.72)


def test_motor_current_is_torque_over_kt_n_when_unsaturated() -> None:
    np.testing.assert_allclose(motor_current(1.44, 0.0, P), 2.0)


def test_friction_opposes_motion_and_shows_in_applied_torque() -> None:
    omega = np.array([-3.0, -0.5, 0.5, 3.0])
    f = friction_torque(omega, P)
    assert np.all(np.sign(f) == np.sign(omega))
    applied = joint_torque(np.full(4, 1.0), omega, P)
    np.testing.assert_allclose(applied, P.torque_per_amp - f)


def test_back_emf_limits_current_in_the_direction_of_motion() -> None:
    lo0, hi0 = current_limits(0.0, P)
    assert (lo0, hi0) == (-P.current_limit, P.current_limit)
    fast = P.supply_voltage / (P.torque_constant * P.gear_ratio) * 0.9  # rad/s
    lo, hi = current_limits(fast, P)
    expected_hi = (P.supply_voltage - P.torque_constant * P.gear_ratio * fast) / P.resistance
    assert hi == pytest.approx(expected_hi)
    assert hi < P.current_limit and lo == -P.current_limit
    assert motor_current(100.0, fast, P) == pytest.approx(expected_hi)


def test_uniform_relative_noise_statistics() -> None:
    current = np.full(200_000, 3.0)
    noise = DriverNoise(kind="uniform_relative", level=0.10, floor_std=0.0)
    ratio = measure_current(current, noise, np.random.default_rng(0)) / current
    assert ratio.min() >= 0.9 and ratio.max() <= 1.1
    assert ratio.mean() == pytest.approx(1.0, abs=1e-3)
    assert ratio.std() == pytest.approx(0.10 / np.sqrt(3), rel=0.01)


def test_gaussian_noise_and_floor_statistics() -> None:
    current = np.zeros(200_000)
    noise = DriverNoise(kind="gaussian", level=0.05, floor_std=0.02)
    reading = measure_current(current, noise, np.random.default_rng(1))
    assert reading.std() == pytest.approx(np.hypot(0.05, 0.02), rel=0.01)
    assert abs(reading.mean()) < 1e-3


def test_noise_is_reproducible_with_a_seed() -> None:
    noise = DriverNoise()
    a = measure_current(np.ones(10), noise, np.random.default_rng(3))
    b = measure_current(np.ones(10), noise, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match="gear_ratio"):
        MotorParams(gear_ratio=0.0)
    with pytest.raises(ValueError, match="torque_constant"):
        MotorParams(torque_constant=float("nan"))
    with pytest.raises(ValueError, match="kind"):
        DriverNoise(kind="pink")  # type: ignore[arg-type]
