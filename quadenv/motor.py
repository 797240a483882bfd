"""BLDC joint motor with gear reduction, and the motor driver that measures its current.

Signal chain per joint (all functions pure and vectorized over any broadcastable shapes; the
formulas themselves live once, compiled, in ``quadenv.kernels``, which the control tick runs)::

    commanded joint torque (N*m)
      -> current command i = tau / (k_t * N), clipped to the driver limit and to the
         back-EMF voltage limit (V_supply - k_e * N * omega) / R           [motor_current]
      -> torque delivered to the joint = k_t * N * i - friction(omega)    [joint_torque]
      -> driver reading i_meas = i + noise                                  [measure_current]
      -> measured torque T_m = k_t * N * i_meas                             [current_to_torque]

With the sensor model (``quadenv.sensors``, the env's default) the reading then gets a
per-episode offset and goes through the driver's ADC (resolution, rails, latency, faults).

Friction is joint-side (gearbox): the motor has to supply it, so it shows in the current, which
is why the estimator needs a learned no-load model at all. The electrical side follows the
usual DC-motor model (as in pybullet's Minitaur ``motor.py``): k_e = k_t in SI units.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from quadenv import kernels

NoiseKind = Literal["uniform_relative", "gaussian", "none"]


@dataclass(frozen=True)
class MotorParams:
    """Electrical and mechanical constants of one joint actuator (all joints identical).

    Attributes:
        torque_constant: k_t, motor side, N*m/A (= back-EMF constant k_e in V*s/rad).
        gear_ratio: N, motor revolutions per joint revolution.
        resistance: winding resistance, ohm.
        supply_voltage: driver bus voltage, V.
        current_limit: driver current limit, A.
        viscous_friction: joint-side viscous friction, N*m*s/rad.
        coulomb_friction: joint-side Coulomb friction, N*m.
        coulomb_smoothing: velocity scale of the tanh that smooths Coulomb friction, rad/s.
    """

    torque_constant: float = 0.08
    gear_ratio: float = 9.0
    resistance: float = 0.2
    supply_voltage: float = 24.0
    current_limit: float = 25.0
    viscous_friction: float = 0.02
    coulomb_friction: float = 0.08
    coulomb_smoothing: float = 0.05

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"MotorParams.{name} must be finite and >= 0, got {value}")
        for name in ("torque_constant", "gear_ratio", "resistance", "current_limit"):
            if getattr(self, name) == 0:
                raise ValueError(f"MotorParams.{name} must be > 0")

    @property
    def torque_per_amp(self) -> float:
        """Joint torque per ampere of motor current, N*m/A."""
        return self.torque_constant * self.gear_ratio

    def as_record(self) -> np.ndarray:
        """These constants as the 0-d, read-only record (``kernels.MOTOR_RECORD``) the
        compiled actuator reads."""
        return _motor_record(self)


@functools.lru_cache(maxsize=256)
def _motor_record(params: MotorParams) -> np.ndarray:
    return kernels.make_record(
        kernels.MOTOR_RECORD, torque_per_amp=params.torque_per_amp,
        supply_voltage=params.supply_voltage, resistance=params.resistance,
        current_limit=params.current_limit, viscous_friction=params.viscous_friction,
        coulomb_friction=params.coulomb_friction, coulomb_smoothing=params.coulomb_smoothing)


@dataclass(frozen=True)
class DriverNoise:
    """Current-measurement noise of the motor driver.

    ``uniform_relative``: i_meas = i * (1 + u), u ~ U(-level, level) (the paper's simulation
    uses 0..10 % of the value); ``gaussian``: i_meas = i + n, n ~ N(0, level^2) with ``level``
    in A. ``floor_std`` (A) adds an absolute Gaussian noise floor to either kind.
    """

    kind: NoiseKind = "uniform_relative"
    level: float = 0.10
    floor_std: float = 0.02

    def __post_init__(self) -> None:
        if self.kind not in ("uniform_relative", "gaussian", "none"):
            raise ValueError(
                f"DriverNoise.kind must be 'uniform_relative', 'gaussian' or 'none', "
                f"got {self.kind!r}"
            )
        if not (self.level >= 0 and self.floor_std >= 0):
            raise ValueError("DriverNoise.level and floor_std must be >= 0")


def friction_torque(omega: np.ndarray, params: MotorParams) -> np.ndarray:
    """Joint-side friction torque opposing the motion, N*m. ``omega``: joint velocity, rad/s."""
    return kernels.friction(_values(omega), params.as_record()[()])


def current_limits(omega: np.ndarray, params: MotorParams) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) achievable motor current at joint velocity ``omega`` (rad/s), A.

    The back-EMF k_e * N * omega eats into the supply voltage, so the current available in
    the direction of motion shrinks with speed (and grows against it, capped by the limit).
    """
    return kernels.current_bounds(_values(omega), params.as_record()[()])


def motor_current(
    commanded_torque: np.ndarray, omega: np.ndarray, params: MotorParams
) -> np.ndarray:
    """Motor current the driver delivers for a commanded joint torque (N*m) at ``omega``, A."""
    return kernels.driver_current(_values(commanded_torque), _values(omega),
                                  params.as_record()[()])


def joint_torque(current: np.ndarray, omega: np.ndarray, params: MotorParams) -> np.ndarray:
    """Torque reaching the joint (what the simulator applies), N*m."""
    return kernels.delivered_torque(_values(current), _values(omega),
                                    params.as_record()[()])


def measure_current(
    current: np.ndarray, noise: DriverNoise, rng: np.random.Generator
) -> np.ndarray:
    """The driver's noisy reading of ``current`` (A), same shape."""
    current = np.asarray(current, dtype=float)
    relative, additive = draw_noise(noise, rng, current.shape)
    return kernels.driver_reading(_values(current), _values(relative), _values(additive))


def draw_noise(
    noise: DriverNoise, rng: np.random.Generator, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Driver noise for readings of ``shape``: reading = current * relative + additive (A).

    Drawing a block of ticks at once gives the same stream as drawing tick by tick only for
    one tick; either way it is reproducible from the generator's seed.
    """
    if noise.kind == "uniform_relative":
        relative = 1.0 + rng.uniform(-noise.level, noise.level, shape)
        additive = np.zeros(shape)
    elif noise.kind == "gaussian":
        relative, additive = np.ones(shape), rng.normal(0.0, noise.level, shape)
    else:
        relative, additive = np.ones(shape), np.zeros(shape)
    if noise.floor_std > 0:
        additive = additive + rng.normal(0.0, noise.floor_std, shape)
    return relative, additive


def current_to_torque(current: np.ndarray, params: MotorParams) -> np.ndarray:
    """Joint torque equivalent of a motor current, N*m (the driver's torque estimate T_m)."""
    return params.torque_per_amp * np.asarray(current, dtype=float)


def torque_to_current(torque: np.ndarray, params: MotorParams) -> np.ndarray:
    """Motor current equivalent of a joint torque, A."""
    return np.asarray(torque, dtype=float) / params.torque_per_amp


def _values(x: np.ndarray | float) -> np.ndarray | float:
    """A float array for the compiled formulas in ``kernels`` (a float for a scalar)."""
    arr = np.asarray(x, dtype=float)
    return arr if arr.ndim else float(arr)
