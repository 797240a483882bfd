"""The event env's ``base_controller``: a residual policy's env, whose zero action is the
scripted controller bit for bit, in real PyBullet episodes."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

from quadenv.scripted import ScriptedController

BASE = (0.5, 0.0, 1.0)  # the mixed course's best blind constant, a residual's usual base
# A bars course above a blind swing's reach: the scripted rules' high swings fire on it.
COURSE = {"ladder": "bars", "level": 8, "course_length": 2.5, "base_action": BASE}


def run(env, policy, seed: int, steps: int):
    """(observations, the number of steps a collision was in the observation) of one
    episode under ``policy(obs) -> action``, at most ``steps`` steps."""
    obs, _ = env.reset(seed=seed)
    trace, collisions = [obs], 0
    layout = env.unwrapped.layout
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        trace.append(obs)
        if "contact_unexpected_contact" in layout:
            collisions += int(obs[layout["contact_unexpected_contact"]].max() > 0.5)
        if terminated or truncated:
            break
    return np.array(trace), collisions


def scripted_policy(env):
    """The scripted controller outside the env, a new one at every episode's first step."""
    state = {}

    def policy(obs):
        if "controller" not in state:
            base = env.unwrapped
            state["controller"] = ScriptedController(base.layout, base.channel, base.dt)
        return state["controller"](obs)
    return policy


@pytest.mark.parametrize("channel", ["estimated", "blind"])
def test_the_zero_action_on_the_scripted_base_is_the_scripted_controller(channel) -> None:
    residual = gym.make("quadenv:QuadImpactEvents-v0", channel=channel,
                        base_controller="scripted", **COURSE)
    outside = gym.make("quadenv:QuadImpactEvents-v0", channel=channel, **COURSE)
    zero = np.zeros(residual.action_space.shape, np.float32)
    inside, hits = run(residual, lambda obs: zero, seed=5, steps=250)
    reference, _ = run(outside, scripted_policy(outside), seed=5, steps=250)
    assert len(inside) > 100 and np.array_equal(inside, reference)
    if channel == "estimated":
        assert hits > 0  # the rules' collision branch ran, not only the heading hold
    # A second episode starts a new controller (its timers and heading from zero).
    again, _ = run(residual, lambda obs: zero, seed=5, steps=250)
    assert np.array_equal(again, inside)
    residual.close()
    outside.close()


def test_the_policy_acts_on_top_of_the_rules_and_the_sum_is_clipped() -> None:
    env = gym.make("quadenv:QuadImpactEvents-v0", base_controller="scripted", **COURSE)
    base = env.unwrapped
    layout = base.layout
    nudge = np.zeros(env.action_space.shape, np.float32)
    nudge[0:12:3] = 0.3  # every leg's clearance up
    nudge[13] = -2.0  # out of the box: the policy's action is clipped first
    rules = None
    obs, _ = env.reset(seed=2)
    for _ in range(60):
        rules = rules or ScriptedController(layout, base.channel, base.dt)
        expected = np.clip(np.clip(nudge, -1, 1) + rules(obs) + np.r_[np.tile(BASE, 4),
                                                                        np.zeros(16)], -1, 1)
        obs, _, terminated, truncated, _ = env.step(nudge)
        np.testing.assert_allclose(obs[layout["last_action"]], expected, atol=1e-6)
        if terminated or truncated:
            break
    env.close()


def test_a_bad_base_controller_is_refused_and_the_setting_survives_pickling() -> None:
    with pytest.raises(ValueError, match=r"base_controller must be one of \(None, 'scripted'\)"):
        gym.make("quadenv:QuadImpactEvents-v0", base_controller="pid")
    env = gym.make("quadenv:QuadImpactEvents-v0", base_controller="scripted")
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    assert copy.base_controller == "scripted"
    env.close()
    copy.close()
