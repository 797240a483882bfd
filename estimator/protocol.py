"""The contact-estimator protocol: what any estimator takes and returns, so the envs, the
estimator lab, the scripted gait and the studies run any of them (``estimator.registry``
builds one by name).

An estimator sees what a real robot's software reads, block by block of control ticks:

    estimator.reset(first_tick, robot)     # the start state, a SensorBlock of 1 tick
    estimate = estimator.run(block)        # every later block, T >= 1 ticks

Shapes (leading axis = tick, T; legs in the order FL, FR, HL, HR; joints (hip, knee)):

==============  ===========  =====================================================
SensorBlock     unit         shape
==============  ===========  =====================================================
q               rad          (T, 4, 2) encoder angles, NaN where a sample is missing
dq              rad/s        (T, 4, 2) the driver's joint velocity, NaN where missing
current         A            (T, 4, 2) the driver's current reading, NaN where missing
gyro            rad/s        (T, 3) base IMU angular rate, body frame
accel           m/s^2        (T, 3) base IMU specific force, body frame (+9.81 z at rest)
truth           -            ``ContactTruth`` or None: the simulator's, privileged
==============  ===========  =====================================================

==================  ======  ===============================================================
ContactEstimate     unit    shape and meaning
==================  ======  ===============================================================
force               N       (T, 4, 2) float64, finite: the foot force in the leg plane
                            (x forward, z up, body frame); zeros where nothing is detected
force_magnitude     N       (T, 4) float64, finite, >= 0: what the event gait reads
detected            -       (T, 4) bool: contact or impact flagged at the tick
force_std           N       (T, 4, 2) float64, finite, >= 0, or None: the estimate's
                            detection floor, the force below which it cannot tell contact
detail              -       the estimator's own result (e.g. ``ImpactResult``), or None
==================  ======  ===============================================================

The estimate of tick k uses the readings of ticks <= k only. ``estimator.registry``
wraps every estimator in ``CheckedEstimator``, so nothing an estimator returns reaches an
observation unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

N_LEGS = 4


@dataclass(frozen=True)
class ContactTruth:
    """The simulator's contact, per tick and leg, for estimators that may read it (the
    oracle, upper bounds): never on a real robot.

    Attributes:
        foot_normal: normal force on the foot link after the tick, (T, 4) N.
        leg_normal: normal force on any link of the leg after the tick, (T, 4) N.
    """

    foot_normal: np.ndarray
    leg_normal: np.ndarray


@dataclass(frozen=True)
class SensorBlock:
    """A block of T control ticks of readings (see the module docstring for shapes)."""

    q: np.ndarray
    dq: np.ndarray
    current: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    truth: ContactTruth | None = None

    @property
    def n_ticks(self) -> int:
        return int(np.shape(self.q)[0])

    def ticks(self, start: int, stop: int | None = None) -> SensorBlock:
        """The block's ticks [start, stop) as a new block (views, not copies)."""
        cut = slice(start, stop)
        truth = None if self.truth is None else ContactTruth(
            self.truth.foot_normal[cut], self.truth.leg_normal[cut])
        return SensorBlock(self.q[cut], self.dq[cut], self.current[cut], self.gyro[cut],
                           self.accel[cut], truth)

    @classmethod
    def concatenate(cls, blocks: list[SensorBlock]) -> SensorBlock:
        """One block over consecutive blocks' ticks."""
        if len(blocks) == 1:
            return blocks[0]
        truth = None
        if all(b.truth is not None for b in blocks):
            truth = ContactTruth(np.concatenate([b.truth.foot_normal for b in blocks]),
                                 np.concatenate([b.truth.leg_normal for b in blocks]))
        return cls(*(np.concatenate([getattr(b, name) for b in blocks])
                     for name in ("q", "dq", "current", "gyro", "accel")), truth)

    def validate(self) -> None:
        """``ValueError`` naming the field whose shape is not the protocol's."""
        n = self.n_ticks
        expected = {"q": (n, N_LEGS, 2), "dq": (n, N_LEGS, 2), "current": (n, N_LEGS, 2),
                    "gyro": (n, 3), "accel": (n, 3)}
        for name, shape in expected.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"SensorBlock.{name} must have shape {shape} (ticks, ...), "
                                 f"got {np.shape(getattr(self, name))}")
        if self.truth is not None:
            for name in ("foot_normal", "leg_normal"):
                if np.shape(getattr(self.truth, name)) != (n, N_LEGS):
                    raise ValueError(f"ContactTruth.{name} must have shape {(n, N_LEGS)}, "
                                     f"got {np.shape(getattr(self.truth, name))}")


@dataclass(frozen=True)
class RobotDescription:
    """What an estimator may know of the robot beyond its readings.

    Attributes:
        hip_offsets: hip joint positions in the body frame, (4, 3) m (from the base IMU).
        link1, link2: hip-to-knee and knee-to-foot lengths, m.
    """

    hip_offsets: np.ndarray
    link1: float = 0.25
    link2: float = 0.25


@dataclass(frozen=True)
class ContactEstimate:
    """An estimator's output over a block (see the module docstring for shapes)."""

    force: np.ndarray
    force_magnitude: np.ndarray
    detected: np.ndarray
    force_std: np.ndarray | None = None
    detail: Any = None

    @classmethod
    def concatenate(cls, estimates: list[ContactEstimate]) -> ContactEstimate:
        """One estimate over consecutive blocks' ticks (``detail`` joined where it has a
        ``concatenate`` classmethod, else the last block's)."""
        if len(estimates) == 1:
            return estimates[0]
        details = [e.detail for e in estimates]
        detail = details[-1]
        if detail is not None and hasattr(type(detail), "concatenate"):
            detail = type(detail).concatenate(details)
        std = None if estimates[0].force_std is None else \
            np.concatenate([e.force_std for e in estimates])
        return cls(np.concatenate([e.force for e in estimates]),
                   np.concatenate([e.force_magnitude for e in estimates]),
                   np.concatenate([e.detected for e in estimates]), std, detail)


@runtime_checkable
class ContactEstimator(Protocol):
    """A contact estimator of a 4-leg, 2-DoF-leg robot at a fixed control rate.

    Attributes:
        name: the registered name (``"ann-ukf"``, ...), for errors and reports.
        dt: control period, s: the estimator is built for one rate.
        has_std: whether ``run`` returns ``force_std`` (the env's ``estimated_with_std``
            channel needs it).
    """

    name: str
    dt: float
    has_std: bool

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        """Start on the first tick's readings (a block of 1 tick) of a new episode or log."""
        ...

    def run(self, block: SensorBlock) -> ContactEstimate:
        """Advance over ``block``'s ticks (after ``reset``) and return their estimate."""
        ...


class EstimatorError(ValueError):
    """An estimator broke the protocol (the message names it and what it did)."""


class EstimatorOptionsError(EstimatorError):
    """A named estimator's factory rejected the options it was given."""
