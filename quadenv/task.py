"""The locomotion task: reward terms and episode end, as pure functions of one env step.

Each term is a formula of named physical quantities (SI), so it can be tested without a
simulator; the env sums them and reports each in ``info["reward_terms"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# N: a link is truly in contact at or above this normal force; the one definition every
# env, metric and report uses (a contact starts at its first tick at or above it).
CONTACT_THRESHOLD = 1.0


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see ``reward_terms`` for the formulas).

    Attributes:
        forward: per m/s of forward body speed, counted up to ``max_speed``.
        max_speed: forward speed beyond which running faster earns nothing more, m/s (the
            course needs ~0.3 m/s to be crossed in time; rewarding speed without a cap
            teaches a policy to sprint and fall).
        upright: per step, times cos(roll) * cos(pitch).
        fall: once, on the step that ends in a fall.
        energy: per J of mechanical joint work, |tau * omega| summed over joints and ticks.
        smoothness: per unit of squared action change ||a_t - a_(t-1)||^2.
        impact: per N of each foot's peak normal force above ``impact_soft_limit``.
        impact_soft_limit: foot normal force tolerated without penalty, N (about twice the
            robot's weight: a stance foot carries ~50 N, a clean touchdown ~100-200 N).
    """

    forward: float = 1.0
    max_speed: float = 0.6
    upright: float = 0.05
    fall: float = 50.0
    energy: float = 0.01
    smoothness: float = 0.01
    impact: float = 0.001
    impact_soft_limit: float = 200.0


@dataclass(frozen=True)
class FallLimits:
    """When an episode ends in a fall.

    Attributes:
        min_body_height: lowest height of the base centre above the course surface right
            under it, m (nominal standing height ~0.42 m; at 0.15 m the body's underside is
            0.10 m off the surface: it has collapsed).
        max_tilt: largest |roll| or |pitch|, rad.
        base_contact: whether the base link touching anything is a fall.
    """

    min_body_height: float = 0.15
    max_tilt: float = 0.7
    base_contact: bool = True


@dataclass(frozen=True)
class StepOutcome:
    """What one env step did, as the task sees it: feeds the reward terms, the fall rule and
    ``info``.

    Attributes:
        progress: forward displacement of the base over the step, m.
        step_time: duration of the step, s.
        roll, pitch: body orientation at the end of the step, rad.
        body_height: height of the base centre above the course surface under it, m.
        base_contact: whether the base link touched anything during the step.
        joint_work: sum over ticks and joints of |tau * omega| * dt, J.
        action, previous_action: this and the last policy action, each (12,) in [-1, 1].
        peak_foot_force: each foot's peak normal contact force during the step, (4,) N.
    """

    progress: float
    step_time: float
    roll: float
    pitch: float
    body_height: float
    base_contact: bool
    joint_work: float
    action: np.ndarray
    previous_action: np.ndarray
    peak_foot_force: np.ndarray


# The keys of ``reward_terms``, in order (``info["reward_terms"]`` has them on reset too).
REWARD_TERM_NAMES = ("forward", "upright", "fall", "energy", "smoothness", "impact")


def reward_terms(outcome: StepOutcome, fell: bool, weights: RewardWeights) -> dict[str, float]:
    """The reward terms of one env step; the reward is their sum.

    With o = ``outcome``: forward = w_f * min(o.progress / o.step_time, max_speed);
    upright = w_u * cos(o.roll) * cos(o.pitch); fall = -w_fall if ``fell`` else 0;
    energy = -w_e * o.joint_work; smoothness = -w_s * ||o.action - o.previous_action||^2;
    impact = -w_i * sum_legs max(0, o.peak_foot_force - impact_soft_limit).
    """
    o = outcome
    excess = np.maximum(0.0, np.asarray(o.peak_foot_force) - weights.impact_soft_limit)
    change = np.asarray(o.action) - np.asarray(o.previous_action)
    return {
        "forward": weights.forward * min(o.progress / o.step_time, weights.max_speed),
        "upright": weights.upright * float(np.cos(o.roll) * np.cos(o.pitch)),
        "fall": -weights.fall if fell else 0.0,
        "energy": -weights.energy * o.joint_work,
        "smoothness": -weights.smoothness * float(change @ change),
        "impact": -weights.impact * float(excess.sum()),
    }


def fall_reason(outcome: StepOutcome, limits: FallLimits) -> str | None:
    """Why the robot counts as fallen after ``outcome`` (``None`` if it has not)."""
    if outcome.body_height < limits.min_body_height:
        return "body_low"
    if max(abs(outcome.roll), abs(outcome.pitch)) > limits.max_tilt:
        return "tilt"
    if limits.base_contact and outcome.base_contact:
        return "base_contact"
    return None


@dataclass(frozen=True)
class EventRewardWeights(RewardWeights):
    """``QuadImpactEvents-v0``'s reward: QuadImpact-v0's terms plus three that leave no
    blind optimum.

    Attributes:
        clearance: per m of each leg's commanded swing clearance above ``free_clearance``,
            per step (always swinging high costs; the v0 reward let a blind gait clear every
            bar at maximum clearance for free).
        free_clearance: clearance with no cost, m (the nominal 0.05 m).
        stumble: per N of each foot's true horizontal contact force above
            ``stumble_soft_limit`` (read at the event sub-blocks' ends, the step's largest).
        stumble_soft_limit: horizontal foot force tolerated, N (stance friction while
            pushing the body ~ 10-20 N per foot).
        success: once, on the step that crosses the finish line.
    """

    clearance: float = 0.4
    free_clearance: float = 0.05
    stumble: float = 0.005
    stumble_soft_limit: float = 30.0
    success: float = 20.0


@dataclass(frozen=True)
class EventStepOutcome(StepOutcome):
    """``StepOutcome`` and what the event env's extra terms read.

    Attributes:
        clearance: each leg's commanded swing clearance at the step's end, (4,) m.
        peak_horizontal_force: each foot's largest true horizontal contact force, (4,) N.
        success: whether the step crossed the finish line.
    """

    clearance: np.ndarray = field(default_factory=lambda: np.zeros(4))
    peak_horizontal_force: np.ndarray = field(default_factory=lambda: np.zeros(4))
    success: bool = False


EVENT_REWARD_TERM_NAMES = REWARD_TERM_NAMES + ("clearance", "stumble", "success")


def event_reward_terms(outcome: EventStepOutcome, fell: bool,
                       weights: EventRewardWeights) -> dict[str, float]:
    """QuadImpact-v0's ``reward_terms`` plus clearance = -w_c * sum_legs max(0, h - h_free);
    stumble = -w_st * sum_legs max(0, F_h - F_h,soft); success = w_s if it succeeded."""
    o = outcome
    terms = reward_terms(o, fell, weights)
    high = np.maximum(0.0, np.asarray(o.clearance) - weights.free_clearance)
    push = np.maximum(0.0, np.asarray(o.peak_horizontal_force) - weights.stumble_soft_limit)
    terms.update(clearance=-weights.clearance * float(high.sum()),
                 stumble=-weights.stumble * float(push.sum()),
                 success=weights.success if o.success else 0.0)
    return terms
