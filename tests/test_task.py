"""Reward terms and fall rules: known answers for the pure task functions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadenv.task import (
    REWARD_TERM_NAMES,
    FallLimits,
    RewardWeights,
    StepOutcome,
    fall_reason,
    reward_terms,
)

W = RewardWeights()
STILL = StepOutcome(progress=0.0, step_time=0.025, roll=0.0, pitch=0.0, body_height=0.4,
                    base_contact=False, joint_work=0.0, action=np.zeros(12),
                    previous_action=np.zeros(12), peak_foot_force=np.zeros(4))


def outcome(**changes) -> StepOutcome:
    return dataclasses.replace(STILL, **changes)


def test_reward_terms_known_answers() -> None:
    terms = reward_terms(outcome(progress=0.01, roll=0.1, pitch=-0.2, joint_work=2.0,
                                 action=np.full(12, 0.5),
                                 peak_foot_force=np.array([100.0, 250.0, 200.0, 300.0])),
                         fell=False, weights=W)
    assert terms["forward"] == pytest.approx(W.forward * 0.4)
    assert terms["fall"] == 0.0
    assert terms["upright"] == pytest.approx(W.upright * np.cos(0.1) * np.cos(0.2))
    assert terms["energy"] == pytest.approx(-W.energy * 2.0)
    assert terms["smoothness"] == pytest.approx(-W.smoothness * 12 * 0.25)
    assert terms["impact"] == pytest.approx(-W.impact * (50.0 + 100.0))
    assert tuple(terms) == REWARD_TERM_NAMES


def test_speed_beyond_the_cap_earns_nothing_and_a_fall_costs() -> None:
    fast = reward_terms(outcome(progress=0.05), True, W)
    assert fast["forward"] == pytest.approx(W.forward * W.max_speed)
    assert fast["fall"] == -W.fall
    back = reward_terms(outcome(progress=-0.01), False, W)
    assert back["forward"] == pytest.approx(-0.4 * W.forward)


def test_penalties_vanish_for_a_gentle_steady_step() -> None:
    terms = reward_terms(outcome(peak_foot_force=np.full(4, W.impact_soft_limit)), False, W)
    assert terms == {"forward": 0.0, "upright": W.upright, "fall": 0.0, "energy": -0.0,
                     "smoothness": -0.0, "impact": -0.0}


def test_fall_reasons() -> None:
    limits = FallLimits()
    assert fall_reason(outcome(roll=0.1, pitch=-0.1), limits) is None
    assert fall_reason(outcome(body_height=0.1), limits) == "body_low"
    assert fall_reason(outcome(pitch=-0.8), limits) == "tilt"
    assert fall_reason(outcome(roll=0.9), limits) == "tilt"
    assert fall_reason(outcome(base_contact=True), limits) == "base_contact"
    assert fall_reason(outcome(base_contact=True), FallLimits(base_contact=False)) is None
