"""The nominal gait: a trot whose swing trajectories the policy adjusts.

Why a trot: the legs have no abduction joint, so the body cannot sway sideways over a
support triangle as a statically stable walk (crawl) needs; a trot keeps two diagonal feet
on the ground at all times and is dynamically stable at these speeds, and twice as fast.

Each leg runs the same cycle, FL/HR half a period apart from FR/HL. Leg phase phi in [0, 1):
swing while phi < ``swing_fraction`` (the foundation's Bezier swing, minimum-jerk timed, from
A = (x0 - L/2, z_td) to B = (x0 + L/2, z_td)), then stance (the foot slides back from B to A
at the constant speed L / T_stance, which pushes the body forward). Everything is a pure
function of time and the per-leg swing parameters (clearance h, step length L, touchdown
height offset dz), so a block of control ticks is computed in one vectorised pass.

Swing parameters follow the policy's command through a first-order low-pass (time constant
``smoothing_time``), so a new action never makes the joint targets jump.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.kinematics import LegGeometry
from quadenv import gait_kernels
from quadenv.swing import (
    bezier_swing,
    joint_targets,
    joint_targets_reference,
    minimum_jerk_phase,
    out_of_reach,
)

# FL, FR, HL, HR: the diagonal pairs FL+HR and FR+HL swing together.
LEG_PHASE_OFFSET = np.array([0.0, 0.5, 0.5, 0.0])
N_SWING_PARAMS = 3  # per leg: clearance, step length, touchdown height offset
SWING_PARAM_NAMES = ("clearance", "step_length", "touchdown_offset")


@dataclass(frozen=True)
class TrotParams:
    """The nominal trot and the physical range each action component maps to (m, s).

    Attributes:
        period: gait cycle, s.
        swing_fraction: share of the cycle a leg is in the air.
        stance_depth: nominal foot depth below the hip in stance, m.
        foot_x: nominal foot x in the hip frame at mid-stance, m.
        clearance, step_length, touchdown_offset: nominal swing parameters (action 0), m.
        *_range: (low, high) each parameter reaches at action -1 and +1, m.
        smoothing_time: time constant of the parameter low-pass, s.
    """

    period: float = 0.4
    swing_fraction: float = 0.5
    stance_depth: float = 0.40
    foot_x: float = 0.0
    clearance: float = 0.05
    step_length: float = 0.10
    touchdown_offset: float = 0.0
    clearance_range: tuple[float, float] = (0.02, 0.16)
    step_length_range: tuple[float, float] = (0.0, 0.20)
    touchdown_offset_range: tuple[float, float] = (-0.08, 0.10)
    smoothing_time: float = 0.02

    def __post_init__(self) -> None:
        if not (self.period > 0 and 0 < self.swing_fraction < 1 and self.smoothing_time > 0):
            raise ValueError("TrotParams needs period > 0, 0 < swing_fraction < 1 and "
                             "smoothing_time > 0")
        for name in SWING_PARAM_NAMES:
            low, high = getattr(self, f"{name}_range")
            if not low <= getattr(self, name) <= high:
                raise ValueError(f"TrotParams.{name}={getattr(self, name)} lies outside "
                                 f"{name}_range=({low}, {high})")

    @property
    def nominal(self) -> np.ndarray:
        """Nominal swing parameters (3,) = (clearance, step length, touchdown offset), m."""
        return np.array([getattr(self, name) for name in SWING_PARAM_NAMES])

    @property
    def ranges(self) -> np.ndarray:
        """(3, 2) = per parameter (low, high), m."""
        return np.array([getattr(self, f"{name}_range") for name in SWING_PARAM_NAMES])


def action_to_swing_params(action: np.ndarray, params: TrotParams) -> np.ndarray:
    """Map an action (4, 3) in [-1, 1] to swing parameters (4, 3), m.

    Piecewise linear: -1 -> low, 0 -> nominal, +1 -> high, so the zero action is the nominal
    gait. Values outside [-1, 1] are clipped.
    """
    return map_action(action, params.nominal, params.ranges)


def nominal_stance(params: TrotParams, geometry: LegGeometry
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (4, 2) rad of the nominal stance at mid-stance, and zero velocities."""
    foot = np.tile([params.foot_x, -params.stance_depth], (4, 1))
    q, _, _ = joint_targets(foot, np.zeros((4, 2)), np.zeros((4, 2)), geometry)
    return q, np.zeros((4, 2))


def map_action(action: np.ndarray, nominal: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Piecewise-linear map of ``action`` (..., k) in [-1, 1] onto values (..., k): -1 ->
    ``ranges[:, 0]``, 0 -> ``nominal`` (k,), +1 -> ``ranges[:, 1]`` (ranges (k, 2)).
    Values outside [-1, 1] are clipped."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return np.where(a >= 0, nominal + a * (ranges[:, 1] - nominal),
                    nominal + a * (nominal - ranges[:, 0]))


@dataclass(frozen=True)
class GaitBlock:
    """Joint targets for a block of control ticks, leading shape (ticks, 4 legs).

    ``q_des`` rad, ``dq_des`` rad/s, each (ticks, 4, 2); ``foot`` the foot targets in the hip
    frame (ticks, 4, 2) m; ``swing`` (ticks, 4) bool; ``phase`` (ticks,) the cycle phase of
    FL in [0, 1).
    """

    q_des: np.ndarray
    dq_des: np.ndarray
    foot: np.ndarray
    swing: np.ndarray
    phase: np.ndarray


class TrotGenerator:
    """Per-leg trot trajectories; holds the gait clock and the smoothed swing parameters."""

    def __init__(self, params: TrotParams, geometry: LegGeometry, dt: float) -> None:
        self.params = params
        self.geometry = geometry
        self.dt = dt
        self._decay = float(np.exp(-dt / params.smoothing_time))
        self.reset()

    def reset(self, phase: float = 0.0) -> None:
        """Restart the clock at cycle ``phase`` with the nominal parameters."""
        self.time = phase * self.params.period
        self.swing_params = np.tile(self.params.nominal, (4, 1))

    def stand(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (4, 2) rad of the nominal stance at mid-stance, and zero velocities."""
        return nominal_stance(self.params, self.geometry)

    def advance(self, swing_params: np.ndarray, n_ticks: int) -> GaitBlock:
        """Targets for the next ``n_ticks`` ticks, with the parameters relaxing towards
        ``swing_params`` (4, 3) m (see ``action_to_swing_params``); compiled
        (``gait_kernels.trot_block``, bit-identical to ``advance_reference``)."""
        p = self.params
        out = np.empty((gait_kernels.TROT_ROWS, n_ticks, 4, 2))
        swing = np.empty((n_ticks, 4), dtype=bool)
        blended = np.empty((n_ticks, 4, N_SWING_PARAMS))
        worst = gait_kernels.trot_block(
            self.time, self.dt, n_ticks, self._decay, self.swing_params,
            np.ascontiguousarray(swing_params, dtype=float), LEG_PHASE_OFFSET, p.period,
            p.swing_fraction, p.stance_depth, p.foot_x, self.geometry.link1,
            self.geometry.link2, out, swing, blended)
        if worst >= 0.0:
            raise out_of_reach(worst, self.geometry)
        times = self.time + np.arange(1, n_ticks + 1) * self.dt
        self.time = float(times[-1])
        self.swing_params = blended[-1]
        return GaitBlock(q_des=out[gait_kernels.T_Q], dq_des=out[gait_kernels.T_DQ],
                         foot=out[gait_kernels.T_FOOT], swing=swing,
                         phase=np.mod(times / p.period, 1.0))

    def advance_reference(self, swing_params: np.ndarray, n_ticks: int) -> GaitBlock:
        """``advance`` in numpy array operations: the formulas as written down, the
        reference the compiled path is tested against (about 20x slower)."""
        p = self.params
        k = np.arange(1, n_ticks + 1)
        times = self.time + k * self.dt
        decay = self._decay ** k[:, None, None]
        blended = swing_params + (self.swing_params - swing_params) * decay  # (ticks, 4, 3)
        clearance, length, offset = np.moveaxis(blended, -1, 0)
        phi = np.mod(times[:, None] / p.period + LEG_PHASE_OFFSET, 1.0)  # (ticks, 4)
        swing = phi < p.swing_fraction
        t_swing = p.swing_fraction * p.period
        t_stance = p.period - t_swing
        z_td = -p.stance_depth + offset
        start = np.stack([p.foot_x - 0.5 * length, z_td], axis=-1)
        end = np.stack([p.foot_x + 0.5 * length, z_td], axis=-1)
        s, ds, dds = minimum_jerk_phase(np.where(swing, phi, 0.0) * p.period, t_swing)
        pos_sw, vel_sw, acc_sw = bezier_swing(start, end, clearance, s[..., None],
                                              ds[..., None], dds[..., None])
        sigma = np.clip((phi - p.swing_fraction) / (1.0 - p.swing_fraction), 0.0, 1.0)
        pos_st = end + (start - end) * sigma[..., None]
        vel_st = np.stack([-length / t_stance, np.zeros_like(length)], axis=-1)
        foot = np.where(swing[..., None], pos_sw, pos_st)
        vel = np.where(swing[..., None], vel_sw, vel_st)
        acc = np.where(swing[..., None], acc_sw, 0.0)
        q_des, dq_des, _ = joint_targets_reference(foot, vel, acc, self.geometry)
        self.time = float(times[-1])
        self.swing_params = blended[-1]
        return GaitBlock(q_des=q_des, dq_des=dq_des, foot=foot, swing=swing,
                         phase=np.mod(times / p.period, 1.0))

    def phase(self) -> float:
        """Current cycle phase of FL in [0, 1)."""
        return float(np.mod(self.time / self.params.period, 1.0))
