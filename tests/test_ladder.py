"""The terrain ladder: its one table, pure seeded courses of every kind and level, the
curriculum's rule, the level-reached metric, and clear errors for bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from quadenv.ladder import (
    LADDER,
    LADDER_KINDS,
    REFERENCE_LEVEL,
    TOP_LEVEL,
    ladder_course,
    ladder_table,
    level_terrain_params,
    next_level,
)
from quadenv.terrain import TerrainParams, generate_course
from studies.stats import level_reached


def test_the_table_rises_from_flat_through_todays_courses_to_beyond_the_swing() -> None:
    assert len(LADDER) >= 11 and LADDER[0].scale == 0.0
    assert [row.level for row in LADDER] == list(range(len(LADDER)))
    today = TerrainParams()
    middle = LADDER[REFERENCE_LEVEL]
    assert middle.scale == 1.0 and middle.step_rise == today.step_rise
    assert middle.bar_height == today.obstacle_height
    assert middle.max_step_height == today.max_step_height
    for low, high in zip(LADDER, LADDER[1:], strict=False):
        assert high.bar_height[1] > low.bar_height[1] and high.stair_rise > low.stair_rise
        assert high.gap_width[1] > low.gap_width[1] and high.gap_depth >= low.gap_depth
    # From level 5 a foot over a trench finds no ground within its reach (0.10 m below the
    # 0.40 m stance on a 0.5 m leg).
    assert LADDER[5].gap_depth > 0.10 and LADDER[4].gap_depth <= 0.10
    # The top bars stand above the swing's highest clearance (0.16 m).
    assert LADDER[TOP_LEVEL].bar_height[1] > 0.16
    assert ladder_table().count("\n") == len(LADDER) + 1


@pytest.mark.parametrize("kind", LADDER_KINDS)
def test_every_course_is_pure_and_its_heights_are_the_levels(kind: str) -> None:
    for level in (0, 3, REFERENCE_LEVEL, TOP_LEVEL):
        a = ladder_course(kind, level, np.random.default_rng(7))
        b = ladder_course(kind, level, np.random.default_rng(7))
        assert a == b and a.kind == kind and a.difficulty == LADDER[level].scale
        row = LADDER[level]
        if level == 0:
            assert a.boxes == ()
            continue
        assert a.boxes, (kind, level)
        bars = [box.top - box.base for box in a.boxes if box.kind == "obstacle"]
        slabs = [box.top for box in a.boxes if box.kind == "step"]
        assert all(row.bar_height[0] - 1e-9 <= h <= row.bar_height[1] + 1e-9 for h in bars)
        if kind in ("steps", "mixed"):
            assert max(slabs) <= row.max_step_height + 1e-9
        if kind == "stairs":
            assert max(slabs) == pytest.approx(row.stair_rise * row.stair_steps)
            assert set(np.round(np.diff(sorted(set(np.round(slabs, 6)))), 6)) == {
                round(row.stair_rise, 6)}
        if kind == "bars":
            assert not slabs
        if kind == "gaps":  # one platform, cut by trenches of the level's width
            assert set(slabs) == {row.gap_depth} and not bars
            assert a.height_at(0.0) == row.gap_depth  # the robot spawns on it
            assert a.boxes[0].x0 < -0.3 and a.boxes[-1].x1 > a.finish_x  # feet behind, run-out
            widths = [b.x0 - a_.x1 for a_, b in zip(a.boxes, a.boxes[1:], strict=False)]
            assert len(widths) >= 3
            assert all(row.gap_width[0] - 1e-9 <= w <= row.gap_width[1] + 1e-9 for w in widths)
            gaps_x = np.array([a_.x1 + 1e-3 for a_ in a.boxes[:-1]])
            assert np.all(a.height_at(gaps_x) == 0.0)  # down to the ground
    # Level 6 of the steps is today's difficulty-1 course, draw for draw.
    today = generate_course("steps", 1.0, np.random.default_rng(3))
    assert ladder_course("steps", REFERENCE_LEVEL, np.random.default_rng(3)).boxes == today.boxes


def test_the_curriculum_promotes_on_a_crossing_and_demotes_on_a_fall() -> None:
    assert next_level(3, crossed=True, fell=False) == 4
    assert next_level(3, crossed=False, fell=True) == 2
    assert next_level(3, crossed=False, fell=False) == 3
    assert next_level(0, crossed=False, fell=True) == 0
    assert next_level(TOP_LEVEL, crossed=True, fell=False) == TOP_LEVEL


def test_bad_levels_and_kinds_get_errors_that_list_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=rf"integer in 0..{TOP_LEVEL}"):
        ladder_course("steps", TOP_LEVEL + 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"integer in 0\.\."):
        level_terrain_params(2.5)
    with pytest.raises(ValueError, match="one of .*stairs"):
        ladder_course("lava", 3, np.random.default_rng(0))


def test_an_unknown_reset_option_is_refused_with_the_valid_ones() -> None:
    env = gym.make("quadenv:QuadImpactFlat-v0", estimator="oracle")
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['levle'\].*'course'"):
        env.reset(seed=0, options={"levle": 3})
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(seed=0, options=[("course", None)])
    env.reset(seed=0, options={"course": ladder_course("stairs", 4, np.random.default_rng(1))})
    env.close()


def test_level_reached_is_the_highest_level_at_half_success_with_an_interval() -> None:
    success = {0: [1] * 10, 1: [1] * 9 + [0], 2: [1] * 6 + [0] * 4, 3: [0] * 10}
    assert level_reached(success)[0] == 2
    level, low, high = level_reached(success)
    assert low <= 1 <= level <= high <= 2
    # A hole in the middle does not stop a higher level from counting.
    assert level_reached({0: [1, 1], 1: [0, 0], 2: [1, 1]})[0] == 2
    assert level_reached({0: [0, 0], 1: [0, 0]}) == (-1, -1, -1)
    assert level_reached({4: [1, 1, 1]}) == (4, 4, 4)
    with pytest.raises(ValueError, match="level 2"):
        level_reached({1: [1], 2: []})


def test_a_ladder_env_runs_its_level_and_the_curriculum_climbs_and_falls() -> None:
    """``ladder=KIND, level=K``: every episode a fresh course of that level; ``reset(options=
    {"level": k})`` moves it; on the event env the curriculum moves it after each episode,
    up on a crossing and down on a fall; ``info["terrain_level"]`` says which."""
    from quadenv.event_env import QuadImpactEventEnv

    env = QuadImpactEventEnv(ladder="bars", level=9, curriculum=True, estimator="oracle",
                             course_length=1.5)
    _, info = env.reset(seed=1)
    assert info["terrain_level"] == 9 and env.course.kind == "bars"
    assert max(b.top - b.base for b in env.course.boxes) <= LADDER[9].bar_height[1] + 1e-9
    env._last_outcome = (True, False)  # as a crossed course leaves it
    _, info = env.reset(seed=2)
    assert info["terrain_level"] == 10
    env._last_outcome = (False, True)  # a fall
    _, info = env.reset(seed=3)
    assert info["terrain_level"] == 9
    _, info = env.reset(seed=4, options={"level": 2})
    assert info["terrain_level"] == 2 and env.course.difficulty == LADDER[2].scale
    with pytest.raises(ValueError, match="integer in 0"):
        env.reset(seed=5, options={"level": 99})
    env.close()
    plain = gym.make("quadenv:QuadImpactFlat-v0", estimator="oracle")
    _, info = plain.reset(seed=0)
    assert "terrain_level" not in info
    with pytest.raises(ValueError, match="needs a ladder env"):
        plain.reset(seed=0, options={"level": 3})
    plain.close()
    with pytest.raises(ValueError, match="one of"):
        gym.make("quadenv:QuadImpact-v0", ladder="lava")


def test_the_robot_spawns_standing_on_a_raised_gaps_course() -> None:
    """A gaps course's platform is under the spawn point: the robot settles on it, at the
    stance height above it, and walks on without falling."""
    from quadenv.event_env import QuadImpactEventEnv

    level = REFERENCE_LEVEL
    env = QuadImpactEventEnv(ladder="gaps", level=level, channel="true")
    env.reset(seed=0)
    z = env.unwrapped._robot.base_position_rpy()[0][2]
    assert LADDER[level].gap_depth > 0.1
    assert z - LADDER[level].gap_depth == pytest.approx(env.trot.stance_depth, abs=0.03)
    for _ in range(20):  # 0.5 s of the trot, before the first trench
        _, _, terminated, _, info = env.step(np.zeros(28))
        assert not terminated, info["fall"]
    env.close()


def test_a_crossed_ladder_course_promotes_in_a_real_episode() -> None:
    from quadenv.event_env import QuadImpactEventEnv

    env = QuadImpactEventEnv(ladder="steps", level=1, curriculum=True, course_length=1.5)
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(28))
        if terminated or truncated:
            break
    assert info["is_success"] and env._last_outcome == (True, False)
    _, info = env.reset(seed=1)
    assert info["terrain_level"] == 2
    env.close()
