"""The named layout of ``QuadImpactEnv``'s flat observation vector.

Users (and saved policies) index blocks by name, ``layout["q"]``, never by magic numbers.
Each block has physical bounds; the env clips into them, so an observation always lies in
its space.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from estimator.pipeline import MAX_ABS_ANGLE, MAX_ABS_VELOCITY

# QuadImpact-v0's ``channel``, the impact channel of the observation: the estimator's,
# with its std, PyBullet's, or none.
ImpactObs = Literal["estimated", "estimated_with_std", "true", "none"]
IMPACT_OBS: tuple[str, ...] = ("estimated", "estimated_with_std", "true", "none")

MAX_ANGULAR_RATE = 50.0  # rad/s: a body turning faster has already crashed
MAX_CURRENT = 50.0  # A: twice the driver limit, room for the reading's noise
MAX_FORCE = 5000.0  # N: ~50x the robot's weight


@dataclass(frozen=True)
class Block:
    """One named slice: ``size`` entries bounded by [low, high] in ``unit``."""

    name: str
    size: int
    low: float
    high: float
    unit: str
    description: str


# The sensor blocks hold readings (``quadenv.sensors``), never the simulator's exact state.
BASE_BLOCKS: tuple[Block, ...] = (
    Block("orientation", 2, -np.pi, np.pi, "rad",
          "body roll, pitch (the IMU's attitude filter)"),
    Block("angular_velocity", 3, -MAX_ANGULAR_RATE, MAX_ANGULAR_RATE, "rad/s",
          "body angular velocity (x, y, z), body frame (gyro reading)"),
    Block("q", 8, -MAX_ABS_ANGLE, MAX_ABS_ANGLE, "rad",
          "joint angles (leg, [hip, knee]) (encoder readings)"),
    Block("dq", 8, -MAX_ABS_VELOCITY, MAX_ABS_VELOCITY, "rad/s",
          "joint velocities (the drivers' filtered encoder difference)"),
    Block("current", 8, -MAX_CURRENT, MAX_CURRENT, "A",
          "measured motor currents (the drivers' ADC readings)"),
    Block("phase", 2, -1.0, 1.0, "-", "gait phase sin, cos"),
    Block("swing", 4, 0.0, 1.0, "-", "swing flag per leg"),
    Block("last_action", 12, -1.0, 1.0, "-", "last action (clipped)"),
)
IMPACT_BLOCKS: tuple[Block, ...] = (
    Block("impact_force", 8, -MAX_FORCE, MAX_FORCE, "N", "foot force (x, z) per leg, body frame"),
    Block("impact_flag", 4, 0.0, 1.0, "-", "contact/impact flag per leg"),
)
UNCERTAINTY_BLOCK = Block("impact_force_std", 8, 0.0, MAX_FORCE, "N",
                          "std of the estimated foot force (x, z)")


@dataclass(frozen=True)
class ObservationLayout:
    """Ordered named slices of the observation; ``channel`` is the env's observation arm
    (QuadImpact-v0's impact channel, one of ``IMPACT_OBS``, or QuadImpactEvents-v0's arm,
    one of ``CHANNELS``)."""

    channel: str
    blocks: tuple[Block, ...]

    @property
    def impact_obs(self) -> str:
        """``channel`` under the name a saved signature gives it."""
        return self.channel

    @property
    def size(self) -> int:
        return sum(b.size for b in self.blocks)

    @cached_property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for b in self.blocks:
            out[b.name] = slice(start, start + b.size)
            start += b.size
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (size,) float32: the observation space's bounds."""
        low = np.concatenate([np.full(b.size, b.low) for b in self.blocks])
        high = np.concatenate([np.full(b.size, b.high) for b in self.blocks])
        return low.astype(np.float32), high.astype(np.float32)

    def __getitem__(self, name: str) -> slice:
        try:
            return self.slices[name]
        except KeyError:
            raise KeyError(f"no observation block {name!r}; this layout has "
                           f"{[b.name for b in self.blocks]}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def signature(self) -> dict[str, object]:
        """What a saved policy records to check it is loaded into a matching env. The arm's
        key is "impact_obs", the name it had when the shipped and archived policies were
        saved, so that their signatures still match."""
        return {"impact_obs": self.channel, "size": self.size,
                "blocks": [[b.name, b.size] for b in self.blocks]}


def observation_layout(channel: ImpactObs) -> ObservationLayout:
    """QuadImpact-v0's layout for an impact channel (one of ``IMPACT_OBS``)."""
    if channel not in IMPACT_OBS:
        raise ValueError(f"channel must be one of {IMPACT_OBS}, got {channel!r}")
    blocks = BASE_BLOCKS
    if channel != "none":
        blocks = blocks + IMPACT_BLOCKS
    if channel == "estimated_with_std":
        blocks = blocks + (UNCERTAINTY_BLOCK,)
    return ObservationLayout(channel=channel, blocks=blocks)


# ----------------------------------------------------------------- QuadImpactEvents-v0

# The arms of QuadImpactEvents (``channel``): what the policy and the event gait get about contact.
Channel = Literal["blind", "currents", "estimated", "true"]
CHANNELS: tuple[str, ...] = ("blind", "currents", "estimated", "true")
DEFAULT_HISTORY = 3  # env steps of contact features in the observation (75 ms at 40 Hz)
MAX_TIME_SINCE = 2.0  # s: the time since a touchdown is clipped here
# Per leg per step, computed from the channel (``quadenv.contact_features``).
CONTACT_FEATURES: tuple[Block, ...] = (
    Block("peak_force", 1, 0.0, MAX_FORCE, "N", "the channel's peak force magnitude"),
    Block("contact_fraction", 1, 0.0, 1.0, "-", "share of the step's ticks in contact"),
    Block("first_contact", 1, 0.0, 1.0, "-",
          "first contact tick / ticks per step (1 if none)"),
    Block("unexpected_contact", 1, 0.0, 1.0, "-",
          "contact in swing before the collision fraction"),
    Block("missing_contact", 1, 0.0, 1.0, "-", "a stance tick without contact"),
    Block("touchdown_height", 1, -0.5, 0.5, "m",
          "last touchdown point's height, level frame, + the nominal stance depth"),
    Block("time_since_touchdown", 1, 0.0, MAX_TIME_SINCE, "s", "time since that touchdown"),
)
CONTACT_FEATURE_NAMES = tuple(b.name for b in CONTACT_FEATURES)


def event_observation_layout(channel: Channel, history: int = DEFAULT_HISTORY,
                             action_size: int = 28) -> ObservationLayout:
    """``QuadImpactEvents-v0``'s layout for an arm (one of ``CHANNELS``).

    Every arm has the body, joint, phase, swing and last-action blocks; ``currents`` adds
    the measured motor currents; ``estimated`` and ``true`` add the contact features of the
    last ``history`` steps, one block per feature named ``contact_<feature>``, each (history,
    leg) = ``history * 4`` entries, newest step first. ``blind`` has neither."""
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
    if not (isinstance(history, int) and history >= 1):
        raise ValueError(f"history must be an int >= 1 (steps), got {history!r}")
    by_name = {b.name: b for b in BASE_BLOCKS}
    blocks = [by_name[name] for name in ("orientation", "angular_velocity", "q", "dq")]
    if channel == "currents":
        blocks.append(by_name["current"])
    blocks += [by_name["phase"], by_name["swing"],
               Block("last_action", action_size, -1.0, 1.0, "-", "last action (clipped)")]
    if channel in ("estimated", "true"):
        blocks += [Block(f"contact_{b.name}", history * 4, b.low, b.high, b.unit,
                         f"{b.description}; (step, leg), newest first")
                   for b in CONTACT_FEATURES]
    return ObservationLayout(channel=channel, blocks=tuple(blocks))
