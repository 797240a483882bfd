"""Domain randomisation of the simulated robot: drawn once per episode from the env's rng."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from quadenv.motor import DriverNoise, MotorParams


@dataclass(frozen=True)
class DomainRandomization:
    """Uniform ranges (low, high) sampled at every reset.

    Attributes:
        friction: lateral friction coefficient of feet and terrain.
        mass_scale: factor on every link's mass (and inertia).
        torque_constant_scale: factor on the motors' k_t (the estimator keeps the nominal
            value, as it would on a real robot whose motors differ from the datasheet).
        noise_level: relative current-noise level of the driver.
    """

    friction: tuple[float, float] = (0.5, 1.1)
    mass_scale: tuple[float, float] = (0.85, 1.15)
    torque_constant_scale: tuple[float, float] = (0.92, 1.08)
    noise_level: tuple[float, float] = (0.05, 0.15)

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            low, high = getattr(self, field.name)
            if not 0 <= low <= high:
                raise ValueError(f"DomainRandomization.{field.name} must be (low, high) with "
                                 f"0 <= low <= high, got {(low, high)}")


@dataclass(frozen=True)
class EpisodePhysics:
    """One episode's physical constants: nominal, or a draw of ``DomainRandomization``."""

    friction: float = 0.8
    mass_scale: float = 1.0
    motor: MotorParams = MotorParams()
    noise: DriverNoise = DriverNoise()


def sample_physics(
    randomization: DomainRandomization | None, rng: np.random.Generator,
    nominal: EpisodePhysics = EpisodePhysics(),
) -> EpisodePhysics:
    """``nominal`` when ``randomization`` is None, else one draw from its ranges."""
    if randomization is None:
        return nominal
    r = randomization
    motor = dataclasses.replace(
        nominal.motor,
        torque_constant=nominal.motor.torque_constant * rng.uniform(*r.torque_constant_scale))
    noise = dataclasses.replace(nominal.noise, level=rng.uniform(*r.noise_level))
    return EpisodePhysics(friction=rng.uniform(*r.friction), mass_scale=rng.uniform(*r.mass_scale),
                          motor=motor, noise=noise)
