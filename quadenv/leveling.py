"""Body leveling: leg-length offsets from the IMU's attitude, a posture reflex of the gait.

The legs have no abduction joint, so the trot's only handle on the body's roll and pitch is
the length of its legs. Climbing or stepping down a slab, the diagonal pair in stance stands
on two levels, the body tilts by up to ~0.5 rad, and the trot tips over its support diagonal
(issue 14's study: about a third of all courses on steps end in a fall, almost all of them
``tilt``). Leveling moves every leg's foot target along the hip frame's z by

    dz_i = -g_pitch * x_i * (pitch + tau * pitch_rate) + g_roll * y_i * (roll + tau * roll_rate)

clipped to +-``limit``, where (x_i, y_i) is leg i's hip in the body frame. At gain 1 this is
the length change that would level a rigid body tilted by (roll, pitch); ``tau`` adds the
damping without which the loop oscillates (an early, stance-only variant with ``tau`` 0
raised the best blind gait's falls on 40 validation step courses from 0.35 to 0.72).
Signs (the IMU's convention): pitch > 0 is nose down, so the front feet reach lower;
roll > 0 is the left side up, so the left feet draw in. The defaults were picked on
validation courses (seeds 1 000 000+) with the best blind gait on steps: it fell on 0.14
of 100 of them with leveling, 0.33 without (0.15 against 0.32 on the 60 not used to pick
them); ``studies.leveling_pilot`` measures them on the test courses.

It reads only the IMU (attitude filter and gyro), so every arm of ``QuadImpactEvents-v0``
can use it, the blind arm included. The offsets apply to swing and stance alike, so a
foot's target never jumps at touchdown or liftoff.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from estimator.kinematics import LegGeometry
from quadenv.swing import joint_targets

if TYPE_CHECKING:
    from quadenv.events import EventBlock


@dataclass(frozen=True)
class LevelingParams:
    """Gains of the leveling reflex (see the module docstring).

    Attributes:
        pitch_gain: share of the geometric pitch correction, -.
        roll_gain: share of the geometric roll correction, -.
        rate_time: weight tau of the angular rates against the angles, s.
        limit: largest |offset| of a foot target, m.
    """

    pitch_gain: float = 1.0
    roll_gain: float = 2.0
    rate_time: float = 0.05
    limit: float = 0.06

    def __post_init__(self) -> None:
        values = (self.pitch_gain, self.roll_gain, self.rate_time, self.limit)
        if not all(np.isfinite(v) and v >= 0 for v in values) or self.limit > 0.15:
            raise ValueError(f"LevelingParams needs finite gains, rate_time and limit >= 0, "
                             f"limit at most 0.15 m; got {self}")


def leg_offsets(attitude: np.ndarray, gyro: np.ndarray, hips: np.ndarray,
                params: LevelingParams) -> np.ndarray:
    """Foot-target offsets along the hip frame's z, (4,) m.

    Args:
        attitude: (roll, pitch) from the IMU's attitude filter, (2,) rad.
        gyro: the gyro's body rates, (3,) rad/s (x and y read as roll and pitch rates).
        hips: hip positions in the body frame, (4, 3) m.
        params: the gains.
    """
    roll, pitch = np.asarray(attitude, dtype=float)
    roll_rate, pitch_rate = np.asarray(gyro, dtype=float)[:2]
    x, y = hips[:, 0], hips[:, 1]
    dz = (-params.pitch_gain * x * (pitch + params.rate_time * pitch_rate)
          + params.roll_gain * y * (roll + params.rate_time * roll_rate))
    if not np.all(np.isfinite(dz)):
        raise ValueError(f"leveling got a non-finite IMU reading: attitude {attitude}, gyro "
                         f"{gyro}")
    return np.clip(dz, -params.limit, params.limit)


def level_block(block: EventBlock, offsets: np.ndarray, geometry: LegGeometry,
                max_reach: float) -> EventBlock:
    """``block`` with every foot target moved by ``offsets`` (4,) m along z.

    The joint angles follow by inverse kinematics; the joint rates stay the plan's, so the
    leg keeps its joint-space motion at its new length. (Mapping the plan's foot velocity
    through the moved pose's Jacobian instead did worse on validation: at ``rate_time``
    0.02 the best blind gait fell on 0.28 of 100 validation step courses, against 0.14.)
    A moved target beyond
    ``max_reach`` of the leg's length is pulled in to it, at rest, as the gait does."""
    foot = block.foot.copy()
    foot[..., 1] += offsets
    dq = block.dq_des
    radius = np.hypot(foot[..., 0], foot[..., 1])
    reach = max_reach * (geometry.link1 + geometry.link2)
    out = radius > reach
    if out.any():
        foot *= np.where(out, reach / np.maximum(radius, 1e-9), 1.0)[..., None]
        dq = np.where(out[..., None], 0.0, dq)
    zeros = np.zeros_like(foot)
    q, _, _ = joint_targets(foot, zeros, zeros, geometry)
    return replace(block, q_des=q, dq_des=dq, foot=foot)
