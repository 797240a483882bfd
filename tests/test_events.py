"""The event-driven trot (``quadenv.events``) on scripted contact sequences, and the event
env (``QuadImpactEvents-v0``) with the true channel on one-box courses in PyBullet."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from estimator.kinematics import LegGeometry
from quadenv.contact_features import FeatureHistory, step_features
from quadenv.event_env import QuadImpactEventEnv, event_ticks, next_difficulty
from quadenv.events import EventTrot, ReflexParams, action_to_reflex_params
from quadenv.observation import CHANNELS, CONTACT_FEATURE_NAMES, event_observation_layout
from quadenv.task import EventRewardWeights, EventStepOutcome, event_reward_terms
from quadenv.terrain import Box, Course
from quadenv.trot import TrotGenerator, TrotParams

TROT, REFLEX, GEOMETRY, DT = TrotParams(), ReflexParams(), LegGeometry(), 1e-3
NOMINAL, DEFAULT_REFLEX = np.tile(TROT.nominal, (4, 1)), np.tile(REFLEX.nominal, (4, 1))
FL = 0  # swings first, from t = 0 (with HR)


def run_ticks(gait: EventTrot, n_sub: int, force_of=lambda gait, block: np.zeros((5, 4))):
    """Advance ``n_sub`` sub-blocks of 5 ticks; the channel reads ``force_of(gait, block)``
    (5, 4) N and the encoders read the targets (perfect tracking). Returns the blocks."""
    blocks = []
    for _ in range(n_sub):
        block = gait.plan(NOMINAL, DEFAULT_REFLEX, 5)
        gait.commit(block, 5)
        gait.observe(block, force_of(gait, block), block.q_des[-1])
        blocks.append(block)
    return blocks


def force_on(leg: int, when) -> callable:
    """A channel with 100 N on ``leg`` on the ticks where ``when(block)`` (5,) holds."""
    def force(gait, block):
        out = np.zeros((5, 4))
        out[when(block), leg] = 100.0
        return out
    return force


def test_without_events_the_gait_is_the_clock_trot() -> None:
    trot = TrotGenerator(TROT, GEOMETRY, DT)
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT, events=False)
    for _ in range(40):  # 1 s: five cycles over the sub-block boundaries
        reference = trot.advance(NOMINAL, 25)
        ours = np.concatenate([gait.advance(NOMINAL, DEFAULT_REFLEX, 5).foot
                               for _ in range(5)])
        np.testing.assert_allclose(ours, reference.foot, atol=1e-9)


def test_early_touchdown_ends_the_swing_at_the_contact_height() -> None:
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    planned = -TROT.stance_depth
    blocks = run_ticks(gait, 70, force_on(FL, lambda b: b.swing_fraction[:, FL] >= 0.72))
    hit = next(i for i, b in enumerate(blocks) if b.swing_fraction[-1, FL] >= 0.72)
    contact_z = blocks[hit].foot[-1, FL, 1]
    assert contact_z - planned > REFLEX.early_margin  # the ground is higher than planned
    assert gait.counts.early_touchdown[FL] == 1 and gait.counts.collision[FL] == 0
    after = blocks[hit + 1]
    assert not after.swing[:, FL].any()  # stance from the next tick on
    assert after.foot[0, FL, 1] == pytest.approx(contact_z - REFLEX.press_depth, abs=2e-3)
    # ... and back to the planned touchdown height within settle_time.
    assert blocks[hit + 1 + int(REFLEX.settle_time / 0.005)].foot[-1, FL, 1] == \
        pytest.approx(planned, abs=1e-9)


def test_late_touchdown_searches_down_until_contact() -> None:
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    swing_end = TROT.swing_fraction * TROT.period
    found_at = swing_end + 0.03  # 30 ms after the planned touchdown: lower ground
    blocks = run_ticks(gait, 60, force_on(FL, lambda b: b.times >= found_at))
    stance = [b for b in blocks if not b.swing[:, FL].any() and b.times[-1] <= found_at]
    drop = -TROT.stance_depth - stance[-1].foot[-1, FL, 1]
    assert drop == pytest.approx(REFLEX.search_speed * (stance[-1].times[-1] - swing_end),
                                 abs=1e-3)
    assert gait.counts.late_touchdown[FL] == 1 and gait.counts.early_touchdown[FL] == 0
    lowest = min(b.foot[:, FL, 1].min() for b in blocks)
    assert -TROT.stance_depth - lowest <= REFLEX.search_depth + 1e-9


def test_search_stops_at_its_depth_without_contact() -> None:
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    blocks = run_ticks(gait, 75)  # the whole stance in the air
    lowest = min(b.foot[:, FL, 1].min() for b in blocks)
    assert lowest == pytest.approx(-TROT.stance_depth - REFLEX.search_depth, abs=1e-9)
    assert gait.counts.late_touchdown.sum() == 0


def test_swing_collision_retracts_lifts_and_extends_the_swing() -> None:
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    nominal_end = TROT.swing_fraction * TROT.period
    blocks = run_ticks(gait, 60, force_on(FL, lambda b: (b.swing_fraction[:, FL] > 0.3)
                                                   & (b.swing_fraction[:, FL] < 0.33)))
    assert gait.counts.collision[FL] == 1 and gait.counts.early_touchdown[FL] == 0
    hit = next(i for i, b in enumerate(blocks) if b.swing_fraction[-1, FL] > 0.3)
    x_hit = blocks[hit].foot[-1, FL, 0]
    following = np.concatenate([b.foot[:, FL] for b in blocks[hit + 1:hit + 8]])
    assert following[0, 0] == pytest.approx(x_hit - REFLEX.retraction)  # first back ...
    trot = TrotGenerator(TROT, GEOMETRY, DT)
    nominal = np.concatenate([trot.advance(NOMINAL, 25).foot for _ in range(8)])
    apex = max(b.foot[:, FL, 1].max() for b in blocks)
    assert apex > nominal[:200, FL, 1].max() + 0.5 * REFLEX.lift  # ... then higher
    swing_ticks = sum(int(b.swing[:, FL].sum()) for b in blocks)  # 0.3 s: one swing
    assert swing_ticks == pytest.approx((nominal_end + REFLEX.extension) / DT, abs=6)


def test_contact_at_liftoff_is_no_event() -> None:
    """A swing starts with the foot on the ground: its unloading contact is ignored."""
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    run_ticks(gait, 4, force_on(FL, lambda b: np.ones(5, bool)))
    assert not gait.airborne[FL] and gait.counts.collision[FL] == 0


def test_unconfirmed_touchdown_searches_on() -> None:
    """One sub-block of contact late in the swing (a false alarm in mid-air), then none."""
    gait = EventTrot(TROT, REFLEX, GEOMETRY, DT)
    blocks = run_ticks(gait, 75, force_on(FL, lambda b: (b.swing_fraction[:, FL] >= 0.72)
                                                   & (b.swing_fraction[:, FL] < 0.745)))
    assert gait.counts.early_touchdown[FL] == 1 and gait.counts.lost_contact[FL] == 1
    lowest = min(b.foot[:, FL, 1].min() for b in blocks)
    assert lowest < -TROT.stance_depth - 0.01  # searched below the planned height


def test_reflex_actions_map_to_their_ranges() -> None:
    ranges = REFLEX.ranges
    np.testing.assert_allclose(action_to_reflex_params(np.zeros((4, 4)), REFLEX),
                               DEFAULT_REFLEX)
    np.testing.assert_allclose(action_to_reflex_params(-np.ones((4, 4)), REFLEX)[0],
                               ranges[:, 0])
    np.testing.assert_allclose(action_to_reflex_params(np.full((4, 4), 7.0), REFLEX)[0],
                               ranges[:, 1])


def test_step_features_known_answers() -> None:
    force = np.zeros((25, 4))
    force[10:, 0] = 50.0  # leg 0: contact from tick 10
    force[5, 1] = 40.0  # leg 1: one tick, early in its swing
    swing = np.zeros((25, 4), bool)
    swing[:, 1] = True
    fraction = np.where(swing, 0.2, 1.0)
    out = step_features(force, np.full(4, 25.0), swing, fraction, 0.6,
                        np.array([0.05, 0.0, -0.02, 0.0]), np.array([0.1, 0.2, 3.0, 0.0]))
    assert out.shape == (4, len(CONTACT_FEATURE_NAMES))
    np.testing.assert_allclose(out[0], [50.0, 15 / 25, 10 / 25, 0.0, 1.0, 0.05, 0.1])
    np.testing.assert_allclose(out[1], [40.0, 1 / 25, 5 / 25, 1.0, 0.0, 0.0, 0.2])
    np.testing.assert_allclose(out[2], [0.0, 0.0, 1.0, 0.0, 1.0, -0.02, 2.0])  # clipped
    history = FeatureHistory(3)
    history.reset(out * 0)
    history.push(out)
    assert history.block(0)[:4].tolist() == [50.0, 40.0, 0.0, 0.0]  # newest first
    assert history.block(0)[4:].tolist() == [0.0] * 8


@pytest.mark.parametrize("channel", CHANNELS)
def test_layout_of_every_arm(channel: str) -> None:
    layout = event_observation_layout(channel, history=3)
    names = [b.name for b in layout.blocks]
    assert ("current" in names) == (channel == "currents")
    has_features = channel in ("estimated", "true")
    for feature in CONTACT_FEATURE_NAMES:
        assert (f"contact_{feature}" in names) == has_features
        if has_features:
            assert layout[f"contact_{feature}"].stop - layout[f"contact_{feature}"].start == 12
    assert layout.size == {"blind": 55, "currents": 63, "estimated": 139, "true": 139}[channel]


@pytest.mark.parametrize("channel", CHANNELS)
def test_env_passes_the_checkers_in_every_arm(channel: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("quadenv:QuadImpactEvents-v0", channel=channel)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.action_space.shape == (28,)
    env.close()


def test_event_env_is_deterministic() -> None:
    def rollout():
        env = gym.make("quadenv:QuadImpactEvents-v0", channel="estimated")
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(30):
            out.append(env.step(rng.uniform(-1, 1, 28).astype(np.float32))[0])
        env.close()
        return np.array(out)

    np.testing.assert_array_equal(rollout(), rollout())


@pytest.mark.parametrize("channel", ["blind", "estimated"])
def test_last_block_is_the_whole_step(channel: str) -> None:
    """The event env runs a step as sub-blocks; ``last_block`` and ``last_swing`` cover all
    of its ticks, as QuadImpact-v0's do, and agree with the step's info and observation."""
    from quadenv.task import CONTACT_THRESHOLD

    env = gym.make("quadenv:QuadImpactEvents-v0", channel=channel)
    base = env.unwrapped
    env.reset(seed=5)
    settle, _ = base.last_block
    assert settle.q.shape[0] > base.ticks_per_step  # the settle block, not a step
    assert base.last_swing.shape == (settle.q.shape[0], 4) and not base.last_swing.any()
    rng = np.random.default_rng(2)
    swung = np.zeros(4, bool)
    for _ in range(20):
        obs, _, terminated, _, info = env.step(rng.uniform(-1, 1, 28).astype(np.float32))
        record, estimate = base.last_block
        n = base.ticks_per_step
        assert record.q.shape == (n, 4, 2) and estimate.detected.shape == (n, 4)
        assert base.last_block[0] is record  # joined once per step
        np.testing.assert_array_equal(record.leg_normal >= CONTACT_THRESHOLD,
                                      info["true_leg_contact_ticks"])
        np.testing.assert_array_equal(estimate.detected, info["estimated_contact_ticks"])
        np.testing.assert_array_equal(estimate.force[-1], info["estimated_force"])
        np.testing.assert_array_equal(base.last_swing[-1], info["swing"])
        q = obs[base.layout["q"]]
        np.testing.assert_allclose(q, record.q[-1].ravel(), atol=1e-6)
        swung |= base.last_swing.any(axis=0)
        if terminated:
            break
    assert swung.all()  # every leg swung in these steps
    env.close()


def _walk(course: Course, channel: str, steps: int = 200):
    env = gym.make("quadenv:QuadImpactEvents-v0", channel=channel)
    env.reset(seed=3, options={"course": course})
    firsts, totals, info = {}, {}, {}
    for _ in range(steps):
        _, _, terminated, _, info = env.step(np.zeros(28, np.float32))
        for key in ("early_touchdowns", "late_touchdowns", "collisions"):
            totals[key] = totals.get(key, 0) + int(info[key].sum())
            if info[key].any():
                firsts.setdefault(key, info["x_position"])
        if terminated:
            break
    env.close()
    return info, totals, firsts


@pytest.mark.parametrize("box", [Box(1.0, 4.0, 0.0, 0.06, "step"),
                                 Box(1.2, 1.24, 0.0, 0.08, "obstacle")], ids=["slab", "bar"])
def test_true_channel_collides_at_the_box_and_crosses_it(box: Box) -> None:
    """Measured (seed 3, 200 steps, zero action): slab 0.06 m at 1.0 m: the first collision
    at base x 0.79 m, the robot reaches 2.6 m (blind: 1.41 m); bar 0.08 m at 1.2 m: first
    collision at 0.95 m, reaches 2.9 m (blind: 0.94 m, stuck at the bar)."""
    course = Course("test", 1.0, (box,), 6.0, 1.2)
    info, totals, firsts = _walk(course, "true")
    assert info["fall"] == "", info["fall"]
    assert totals["collisions"] >= 1
    # The front feet reach ~0.2-0.35 m ahead of the base centre.
    assert box.x0 - 0.45 <= firsts["collisions"] <= box.x0
    blind, _, _ = _walk(course, "blind")
    assert info["x_position"] > box.x1 if box.kind == "obstacle" else info["x_position"] > 2.0
    assert info["x_position"] > blind["x_position"] + 0.5


def test_curriculum_rule() -> None:
    assert next_difficulty(0.5, 0.9) == pytest.approx(0.6)
    assert next_difficulty(0.5, 0.1) == pytest.approx(0.4)
    assert next_difficulty(0.5, 0.5) == 0.5
    assert next_difficulty(1.0, 1.0) == 1.0 and next_difficulty(0.1, 0.0) == 0.1


def test_event_reward_terms_known_answers() -> None:
    w = EventRewardWeights()
    outcome = EventStepOutcome(
        progress=0.0, step_time=0.025, roll=0.0, pitch=0.0, body_height=0.4,
        base_contact=False, joint_work=0.0, action=np.zeros(28), previous_action=np.zeros(28),
        peak_foot_force=np.zeros(4), clearance=np.array([0.16, 0.05, 0.05, 0.10]),
        peak_horizontal_force=np.array([50.0, 0.0, 0.0, 0.0]), success=True)
    terms = event_reward_terms(outcome, False, w)
    assert terms["clearance"] == pytest.approx(-w.clearance * (0.11 + 0.05))
    assert terms["stumble"] == pytest.approx(-w.stumble * (50.0 - w.stumble_soft_limit))
    assert terms["success"] == w.success


@pytest.mark.parametrize(("channel", "leveling"),
                         [("estimated", False), ("true", False), ("blind", True),
                          ("estimated", True)])
def test_any_action_in_the_box_keeps_the_targets_reachable(channel: str, leveling: bool) -> None:
    """Random actions (corners included) on mixed ground, with and without the leveling
    reflex: no target out of reach, no NaN, observations in the space."""
    env = gym.make("quadenv:QuadImpactEvents-v0", channel=channel, leveling=leveling)
    rng = np.random.default_rng(5)
    for episode in range(2):
        obs, _ = env.reset(seed=100 + episode)
        for step in range(150):
            action = rng.choice([-1.0, 1.0], 28) if step % 2 else rng.uniform(-1, 1, 28)
            obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            if terminated or truncated:
                break
    env.close()


def test_channel_shuffle_keeps_the_values_and_loses_where_and_when() -> None:
    from quadenv.channel_shuffle import ChannelShuffle

    shuffle = ChannelShuffle(np.random.default_rng(0), memory=400)
    # Leg 0 in contact (100 N) for the first half of every 100 ticks, the others never.
    force = np.zeros((2000, 4))
    force[(np.arange(2000) % 100) < 50, 0] = 100.0
    out = np.concatenate([shuffle(block) for block in np.split(force, 400)])
    assert set(np.unique(out)) <= {0.0, 100.0}  # only values the channel had
    late = slice(400, None)  # once the memory is full: 1/8 of the pool reads 100 N
    assert out[late].mean() == pytest.approx(force[late].mean(), abs=1.0)
    # Every leg reads contact as often, and the timing no longer follows leg 0's.
    per_leg = (out[late] > 0).mean(axis=0)
    assert per_leg == pytest.approx(np.full(4, 0.125), abs=0.02)
    assert abs(np.corrcoef(out[late, 0], force[late, 0])[0, 1]) < 0.05
    with pytest.raises(ValueError, match="ticks, 4"):
        shuffle(np.zeros(4))


def test_shuffled_channel_env_runs_and_refuses_an_arm_without_a_channel() -> None:
    with pytest.raises(ValueError, match="shuffle_channel needs a contact channel"):
        QuadImpactEventEnv(channel="blind", shuffle_channel=True)
    env = QuadImpactEventEnv(channel="estimated", shuffle_channel=True, course_length=1.5)
    plain = QuadImpactEventEnv(channel="estimated", course_length=1.5)
    runs = []
    for e in (env, plain, env):
        obs, _ = e.reset(seed=5)
        trace = [obs]
        for _ in range(20):
            obs, *_ = e.step(np.zeros(28, np.float32))
            trace.append(obs)
        runs.append(np.array(trace))
        assert np.isfinite(trace).all()
    assert np.array_equal(runs[0], runs[2])  # seeded: the shuffle repeats
    features = env.layout["contact_peak_force"]
    assert not np.array_equal(runs[0][:, features], runs[1][:, features])
    env.close()
    plain.close()


def test_features_only_shuffle_leaves_the_gait_its_channel() -> None:
    """``shuffle_channel="features"``: the policy's contact features read the shuffled
    channel, the gait's events the real one; under the same actions the robot moves as
    without the shuffle, while the full shuffle moves it otherwise."""
    with pytest.raises(ValueError, match="shuffle_channel must be"):
        QuadImpactEventEnv(channel="estimated", shuffle_channel="events")
    course = Course("test", 1.0, (Box(0.8, 0.9, 0.0, 0.08, "obstacle"),), 1.5, 1.2)
    traces = {}
    for mode in (False, "features", True):
        env = QuadImpactEventEnv(channel="true", shuffle_channel=mode)
        obs, _ = env.reset(seed=4, options={"course": course})
        obs_trace, moved, events = [obs], [], 0
        for _ in range(60):
            obs, _, terminated, _, info = env.step(np.zeros(28, np.float32))
            obs_trace.append(obs)
            moved.append(env.unwrapped.robot.base_state()[0].copy())
            events += sum(int(info[k].sum()) for k in ("early_touchdowns", "late_touchdowns",
                                                        "collisions", "lost_contacts"))
            if terminated:
                break
        traces[mode] = (np.array(obs_trace), np.array(moved), events)
        features = env.layout["contact_peak_force"]
        env.close()
    plain, feats, full = traces[False], traces["features"], traces[True]
    assert plain[2] > 0  # the gait reacted to contact events on this course
    np.testing.assert_array_equal(feats[1], plain[1])  # the same motion, event for event
    assert feats[2] == plain[2]
    assert not np.array_equal(feats[0][:, features], plain[0][:, features])
    assert full[1].shape != plain[1].shape or not np.array_equal(full[1], plain[1])


@pytest.mark.parametrize("env_id", ["QuadImpact-v0", "QuadImpactEvents-v0"])
def test_base_action_is_what_the_zero_action_means(env_id: str) -> None:
    """A residual policy's env: zero + base_action walks exactly as the base action does."""
    base = (0.5, 0.0, 1.0)
    shifted = gym.make(f"quadenv:{env_id}", base_action=base, course_length=1.5)
    plain = gym.make(f"quadenv:{env_id}", course_length=1.5)
    constant = np.zeros(plain.action_space.shape, np.float32)
    constant[:12] = np.tile(base, 4)
    traces = []
    for env, action in ((shifted, np.zeros_like(constant)), (plain, constant)):
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for _ in range(15):
            trace.append(env.step(action)[0])
        traces.append(np.array(trace))
    assert np.array_equal(*traces)
    # The sum is clipped to the box: +1 on top of +1 is +1.
    obs, _ = shifted.reset(seed=3)
    assert np.array_equal(shifted.unwrapped.applied_action(np.ones(constant.shape)),
                          np.ones(constant.shape))
    with pytest.raises(ValueError, match="base_action"):
        gym.make(f"quadenv:{env_id}", base_action=(0.5, 2.0, 0.0))
    with pytest.raises(ValueError, match="base_action"):
        gym.make(f"quadenv:{env_id}", base_action=(0.5, 0.0))
    shifted.close()
    plain.close()


def test_foot_offset_keeps_the_plan_frame_for_anchors_and_the_real_foot_for_heights() -> None:
    """A leveled leg (targets moved by ``foot_offset`` after planning) reads its measured
    foot back in the plan's frame for the stance anchor, but reports the real foot's height
    as the touchdown height feature."""
    from estimator.kinematics import inverse_kinematics

    offset = np.array([-0.03, 0.0, 0.0, 0.0])  # lower: the anchor's min() would see it
    plain, leveled = (EventTrot(TROT, REFLEX, GEOMETRY, DT) for _ in range(2))
    hit = force_on(FL, lambda b: b.swing_fraction[:, FL] >= 0.72)
    for _ in range(70):
        blocks = [gait.plan(NOMINAL, DEFAULT_REFLEX, 5) for gait in (plain, leveled)]
        for gait, block in zip((plain, leveled), blocks, strict=True):
            gait.commit(block, 5)
        plain.observe(blocks[0], hit(plain, blocks[0]), blocks[0].q_des[-1])
        moved = blocks[1].foot[-1] + np.stack([np.zeros(4), offset], -1)
        leveled.observe(blocks[1], hit(leveled, blocks[1]), inverse_kinematics(moved, GEOMETRY),
                        foot_offset=offset)
    assert plain.counts.early_touchdown[FL] == leveled.counts.early_touchdown[FL] == 1
    np.testing.assert_allclose(leveled.anchor, plain.anchor, atol=1e-9)
    assert leveled.touchdown_height[FL] == pytest.approx(plain.touchdown_height[FL] - 0.03,
                                                         abs=1e-9)


def test_event_env_takes_control_hz_with_whole_event_sub_blocks() -> None:
    """QuadImpact-v0's control_hz: at 500 Hz the event sub-block is 3 ticks (6 ms), a
    policy step of 500/21 Hz is 21 ticks (7 sub-blocks), and a step of no whole sub-blocks
    is refused; the default step is 12 ticks (24 ms), at 1 kHz 25 in sub-blocks of 5."""
    assert [event_ticks(hz) for hz in (1000.0, 500.0, 2000.0, 400.0, 200.0, 100.0)] == \
        [5, 3, 10, 2, 1, 1]
    assert QuadImpactEventEnv(terrain="flat").ticks_per_step == 12
    one_khz = QuadImpactEventEnv(terrain="flat", control_hz=1000.0)
    assert one_khz.ticks_per_step == 25 and one_khz.event_ticks == 5
    env = QuadImpactEventEnv(terrain="flat", control_hz=500.0, policy_hz=500.0 / 21,
                             course_length=1.5)
    obs, info = env.reset(seed=0)
    assert env.ticks_per_step == 21 and env.event_ticks == 3
    assert env.dt == pytest.approx(0.042)
    assert env.scene.time_step == pytest.approx(2e-3) and env.gait.dt == pytest.approx(2e-3)
    assert env.estimator.dt == pytest.approx(2e-3)
    for _ in range(10):
        obs, _, terminated, _, info = env.step(np.zeros(28))
        assert env.observation_space.contains(obs) and not terminated
    record, estimate = env.last_block
    assert record.q.shape[0] == estimate.force.shape[0] == 21
    assert info["true_leg_contact_ticks"].shape == (21, 4) and env.last_swing.shape == (21, 4)
    env.close()
    with pytest.raises(ValueError, match="multiple of 3 control ticks"):
        QuadImpactEventEnv(control_hz=500.0, policy_hz=25.0)  # 20 ticks
    with pytest.raises(ValueError, match="multiple of 5 control ticks"):
        QuadImpactEventEnv(control_hz=1000.0, policy_hz=1000.0 / 12)  # 12 ticks
    with pytest.raises(ValueError, match="control_hz"):
        QuadImpactEventEnv(control_hz=50.0)


def test_event_env_takes_an_estimator_calibration_file() -> None:
    """QuadImpact-v0's estimator_calibration: the shipped calibration file given as a file
    is the calibrated preset, so the episode is the same."""
    from estimator.pipeline import calibration_path

    episodes = []
    for kwargs in ({"estimator": "ann-ukf"},
                   {"estimator_calibration": str(calibration_path("body", 500.0))}):
        env = gym.make("quadenv:QuadImpactEventsSteps-v0", **kwargs)
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(0)
        steps = [obs]
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-1, 1, 28))
            steps.append(obs)
        episodes.append(np.array(steps))
        env.close()
    np.testing.assert_array_equal(episodes[0], episodes[1])
    with pytest.raises(FileNotFoundError):
        QuadImpactEventEnv(estimator_calibration="no-such-calibration.json")
