"""The nominal trot and the action -> swing-parameter map (pure, no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.kinematics import LegGeometry, forward_kinematics
from quadenv.trot import (
    LEG_PHASE_OFFSET,
    TrotGenerator,
    TrotParams,
    action_to_swing_params,
)

DT = 1e-3
PARAMS = TrotParams()


def generator() -> TrotGenerator:
    return TrotGenerator(PARAMS, LegGeometry(), DT)


def test_action_map_hits_low_nominal_high_and_clips() -> None:
    ranges, nominal = PARAMS.ranges, PARAMS.nominal
    for a, expected in ((-1.0, ranges[:, 0]), (0.0, nominal), (1.0, ranges[:, 1]),
                        (7.0, ranges[:, 1]), (-3.0, ranges[:, 0])):
        np.testing.assert_allclose(action_to_swing_params(np.full((4, 3), a), PARAMS),
                                   np.tile(expected, (4, 1)))
    half = action_to_swing_params(np.full((4, 3), 0.5), PARAMS)
    np.testing.assert_allclose(half[0], 0.5 * (nominal + ranges[:, 1]))


def test_params_reject_a_nominal_outside_its_range() -> None:
    with pytest.raises(ValueError, match="clearance"):
        TrotParams(clearance=0.5)
    with pytest.raises(ValueError, match="swing_fraction"):
        TrotParams(swing_fraction=1.0)


def test_diagonal_pairs_alternate_and_two_feet_always_support() -> None:
    gen = generator()
    block = gen.advance(np.tile(PARAMS.nominal, (4, 1)), 2000)
    swing = block.swing
    np.testing.assert_array_equal(swing[:, 0], swing[:, 3])  # FL with HR
    np.testing.assert_array_equal(swing[:, 1], swing[:, 2])  # FR with HL
    assert np.all(swing[:, 0] != swing[:, 1])
    assert abs(swing.mean() - PARAMS.swing_fraction) < 0.01
    assert LEG_PHASE_OFFSET.shape == (4,)


def test_nominal_gait_geometry_and_continuity() -> None:
    gen = generator()
    block = gen.advance(np.tile(PARAMS.nominal, (4, 1)), 800)  # two cycles
    foot = block.foot
    depth = -PARAMS.stance_depth
    stance = ~block.swing
    np.testing.assert_allclose(foot[..., 1][stance], depth, atol=1e-12)
    apex = foot[..., 1][block.swing].max()
    np.testing.assert_allclose(apex, depth + PARAMS.clearance, atol=1e-4)
    x = foot[..., 0]
    np.testing.assert_allclose([x.min(), x.max()], [-0.05, 0.05], atol=1e-9)
    # Targets are continuous tick to tick (no jumps at lift-off or touchdown).
    assert np.abs(np.diff(foot, axis=0)).max() < 2e-3
    # Joint targets reproduce the foot targets.
    np.testing.assert_allclose(forward_kinematics(block.q_des), foot, atol=1e-9)
    # The stance foot slides back at L / T_stance.
    dx = np.diff(x, axis=0)[stance[1:] & stance[:-1]]
    np.testing.assert_allclose(dx / DT, -PARAMS.step_length / (0.5 * PARAMS.period), rtol=1e-6)


def test_blocks_compose_and_parameters_relax_smoothly() -> None:
    target = action_to_swing_params(np.ones((4, 3)), PARAMS)
    one, two = generator(), generator()
    whole = one.advance(target, 50)
    first, second = two.advance(target, 20), two.advance(target, 30)
    np.testing.assert_allclose(np.concatenate([first.q_des, second.q_des]), whole.q_des,
                               atol=1e-12)
    # After 5 time constants the parameters have (almost) reached the command.
    long = generator()
    long.advance(target, int(5 * PARAMS.smoothing_time / DT))
    np.testing.assert_allclose(long.swing_params, target, atol=0.01 * np.abs(target).max())


def test_stand_is_the_mid_stance_pose() -> None:
    q, dq = generator().stand()
    np.testing.assert_allclose(forward_kinematics(q), np.tile([0.0, -0.40], (4, 1)), atol=1e-12)
    assert not dq.any()
