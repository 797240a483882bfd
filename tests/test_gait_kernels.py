"""The compiled gait (``quadenv.gait_kernels``) against its numpy reference formulas."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from estimator.kinematics import LegGeometry, forward_kinematics
from quadenv.swing import joint_targets, joint_targets_reference
from quadenv.trot import TrotGenerator, TrotParams

GEOMETRY = LegGeometry(0.25, 0.25)
# numpy's arccos/arctan2/power round differently from libm's in the last bit; through the
# 2x2 inverse near a bent-but-not-straight knee that grows to ~1e-13 in the rates.
ANGLE_TOL, RATE_TOL = 1e-12, 1e-10


def test_joint_targets_match_the_numpy_formulas_and_round_trip():
    rng = np.random.default_rng(0)
    q_true = np.column_stack([rng.uniform(-1.0, 1.0, 2000), rng.uniform(0.2, 2.5, 2000)])
    foot = forward_kinematics(q_true, GEOMETRY)
    vel, acc = rng.normal(size=(2, 2000, 2))
    compiled = joint_targets(foot, vel, acc, GEOMETRY)
    reference = joint_targets_reference(foot, vel, acc, GEOMETRY)
    np.testing.assert_allclose(compiled[0], q_true, atol=1e-9)
    np.testing.assert_allclose(compiled[0], reference[0], rtol=0, atol=ANGLE_TOL)
    for got, want in zip(compiled[1:], reference[1:], strict=True):
        np.testing.assert_allclose(got, want, rtol=RATE_TOL, atol=RATE_TOL)


def test_joint_targets_broadcast_and_keep_the_leading_shape():
    foot = np.tile([0.02, -0.4], (3, 4, 1))
    q, dq, ddq = joint_targets(foot, np.zeros(2), np.zeros((4, 2)), GEOMETRY)
    assert q.shape == dq.shape == ddq.shape == (3, 4, 2)
    assert np.all(dq == 0.0) and np.all(np.isfinite(ddq))


@pytest.mark.parametrize(("geometry", "target"), [
    (GEOMETRY, (0.0, -0.51)),  # beyond the stretched leg
    (LegGeometry(0.25, 0.15), (0.0, -0.05)),  # inside the folded leg's reach
])
def test_targets_out_of_reach_raise_a_clear_error(geometry, target):
    foot = np.array([[0.0, -0.3], target])
    with pytest.raises(ValueError, match="out of reach"):
        joint_targets(foot, np.zeros((2, 2)), np.zeros((2, 2)), geometry)


def test_a_stretched_leg_gives_inf_rates_not_a_crash():
    q, dq, _ = joint_targets(np.array([0.0, -0.5]), np.array([0.1, 0.0]), np.zeros(2),
                             GEOMETRY)
    assert np.allclose(q, 0.0) and not np.all(np.isfinite(dq))


def test_compiled_trot_matches_the_reference_over_random_commands():
    rng = np.random.default_rng(1)
    params = TrotParams()
    ranges = params.ranges
    worst = dict.fromkeys(("q_des", "dq_des", "foot"), 0.0)
    for _ in range(20):
        compiled = TrotGenerator(params, GEOMETRY, 1e-3)
        compiled.reset(rng.uniform())
        reference = copy.deepcopy(compiled)
        for _ in range(15):
            command = rng.uniform(ranges[:, 0], ranges[:, 1], (4, 3))
            n = int(rng.integers(1, 40))
            got, want = compiled.advance(command, n), reference.advance_reference(command, n)
            np.testing.assert_array_equal(got.swing, want.swing)
            np.testing.assert_array_equal(got.phase, want.phase)
            for name in worst:
                worst[name] = max(worst[name], np.abs(getattr(got, name)
                                                      - getattr(want, name)).max())
            assert compiled.time == reference.time
            np.testing.assert_allclose(compiled.swing_params, reference.swing_params, rtol=0,
                                       atol=1e-15)
    assert worst["foot"] < 1e-14 and worst["q_des"] < ANGLE_TOL and worst["dq_des"] < RATE_TOL


def test_compiled_trot_raises_like_the_reference_when_out_of_reach():
    short = LegGeometry(0.2, 0.2)  # the nominal stance depth 0.40 m plus an offset is beyond it
    params = TrotParams()
    command = np.tile([0.05, 0.1, -0.08], (4, 1))
    for advance in (TrotGenerator(params, short, 1e-3).advance,
                    TrotGenerator(params, short, 1e-3).advance_reference):
        with pytest.raises(ValueError, match="out of reach"):
            advance(command, 25)


@pytest.mark.parametrize("events", [True, False])
def test_compiled_event_plan_matches_the_reference_through_random_events(events):
    """Two event trots, one planning compiled and one in numpy, fed the same random
    commands, contacts and joint readings: the same plans (to rounding), the same events."""
    from quadenv.events import EventTrot, ReflexParams, action_to_reflex_params

    rng = np.random.default_rng(2 + events)
    params, reflex, geometry = TrotParams(), ReflexParams(), LegGeometry()
    ranges = params.ranges
    seen = dict.fromkeys(("early_touchdown", "late_touchdown", "collision", "lost_contact"), 0)
    for episode in range(6):
        share = (0.03, 0.3, 0.6)[episode % 3]
        compiled = EventTrot(params, reflex, geometry, 1e-3, events=events)
        compiled.reset(rng.uniform())
        reference = copy.deepcopy(compiled)
        for _ in range(40):
            command = rng.uniform(ranges[:, 0], ranges[:, 1], (4, 3))
            reflexes = action_to_reflex_params(rng.uniform(-1, 1, (4, 4)), reflex)
            plans = [gait.plan(command, reflexes, 25) for gait in (compiled, reference)]
            planned_at, done = 0, 0
            while done < 25:
                begin = done - planned_at
                got, want = (plan.ticks(begin, begin + 5) for plan in plans)
                for name in ("swing", "times"):
                    np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
                np.testing.assert_allclose(got.swing_fraction, want.swing_fraction, rtol=0,
                                           atol=1e-12)
                np.testing.assert_allclose(got.foot, want.foot, rtol=0, atol=1e-12)
                np.testing.assert_allclose(got.q_des, want.q_des, rtol=0, atol=ANGLE_TOL)
                np.testing.assert_allclose(got.dq_des, want.dq_des, rtol=1e-9, atol=RATE_TOL)
                for gait, plan in zip((compiled, reference), plans, strict=True):
                    gait.commit(plan, begin + 5, begin)
                done += 5
                # Contact on 3-60 % of the leg-ticks (rare ones lose touchdowns), strong
                # enough for any trigger.
                force = np.where(rng.uniform(size=(5, 4)) < share, 150.0, 0.0)
                q_reading = got.q_des[-1] + rng.normal(0, 0.01, (4, 2))
                pitch = rng.normal(0, 0.05)
                changed = [gait.observe(sub, force, q_reading, pitch)
                           for gait, sub in ((compiled, got), (reference, want))]
                assert changed[0] == changed[1]
                if changed[0] and done < 25:
                    plans = [gait.plan(command, reflexes, 25 - done)
                             for gait in (compiled, reference)]
                    planned_at = done
            counts, reference_counts = compiled.take_counts(), reference.take_counts()
            for name in seen:
                np.testing.assert_array_equal(getattr(counts, name),
                                              getattr(reference_counts, name))
                seen[name] += int(getattr(counts, name).sum())
            for name in ("tick", "reflexes", "airborne", "confirmed"):
                np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name))
            for name in ("anchor", "anchor_time", "search_start", "swing_end", "start_point"):
                np.testing.assert_allclose(getattr(compiled, name), getattr(reference, name),
                                           rtol=0, atol=1e-12)
    # Every kind of event happened (none without events).
    assert all(seen.values()) if events else not any(seen.values()), seen
