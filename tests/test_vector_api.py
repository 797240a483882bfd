"""The env as other codebases drive it: Gymnasium's vector envs and vector wrappers, SB3's vector
envs, and the API surface they touch (spec, metadata, pickling, dtypes, episode statistics).

Every vector test runs until each env has ended at least two episodes, across both a fall
(terminated) and the time limit (truncated): an env that has just auto-reset is where a
changing info shape breaks the stacking.
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import vector as vector_wrappers
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import quadenv

IMPACT_MODES = ({}, {"channel": "true"}, {"channel": "none"},
                {"channel": "estimated_with_std"})
MODE_IDS = ["estimated", "true", "none", "std"]
# Steps: with these seeds, random actions fall within it in some episodes and time out in others.
SHORT_EPISODE = 40


def _signature(info: dict) -> dict:
    """Key -> (type, shape, dtype) for every entry, recursing into dicts."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _signature(value)
        else:
            array = np.asarray(value)
            out[key] = (type(value).__name__, array.shape, array.dtype.str)
    return out


@pytest.mark.parametrize("env_id", list(quadenv.ENV_IDS))
@pytest.mark.parametrize("kwargs", IMPACT_MODES, ids=MODE_IDS)
def test_info_has_one_shape_and_dtype_on_reset_and_every_step(env_id, kwargs) -> None:
    limit = 10  # steps: three episodes end in the loop, by a fall or the time limit
    env = gym.make(env_id, max_episode_steps=limit, **kwargs)
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=0)
    expected = _signature(info)
    assert expected["true_contact_ticks"][1] == (env.unwrapped.ticks_per_step, 4)
    ends = 0
    for _ in range(3 * limit):
        _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 12))
        assert _signature(info) == expected
        if terminated or truncated:
            ends += 1
            _, info = env.reset()
            assert _signature(info) == expected
    assert ends >= 2
    env.close()


def _run_vector_env(envs: gym.vector.VectorEnv, seed: int, max_steps: int = 400):
    """Random actions until every env has ended two episodes; returns the step count, the
    (terminated, truncated) flags seen, and the last infos."""
    envs.reset(seed=seed)
    envs.action_space.seed(seed)
    ends = np.zeros(envs.num_envs, dtype=int)
    saw_terminated = saw_truncated = False
    for step in range(1, max_steps + 1):
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert obs.shape == (envs.num_envs, *envs.single_observation_space.shape)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
        assert infos["true_contact_ticks"].shape == (envs.num_envs, 12, 4)
        saw_terminated |= bool(terminated.any())
        saw_truncated |= bool(truncated.any())
        ends += terminated | truncated
        if ends.min() >= 2:
            return step, (saw_terminated, saw_truncated), infos
    raise AssertionError(f"only {ends} episodes ended in {max_steps} steps")


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_runs_through_episode_ends(mode) -> None:
    envs = gym.make_vec("quadenv:QuadImpact-v0", num_envs=2, vectorization_mode=mode,
                        max_episode_steps=SHORT_EPISODE)
    _, (terminated, truncated), infos = _run_vector_env(envs, seed=0)
    assert terminated and truncated, "both ways an episode ends (fall, time limit) must be crossed"
    assert set(infos["reward_terms"]) >= {"forward", "fall"}
    assert infos["fall"].dtype == object and infos["estimated_force"].shape == (2, 4, 2)
    envs.close()


def test_gymnasium_vector_wrappers_run_through_episode_ends() -> None:
    envs = gym.make_vec("quadenv:QuadImpact-v0", num_envs=2, vectorization_mode="sync",
                        max_episode_steps=SHORT_EPISODE)
    envs = vector_wrappers.RecordEpisodeStatistics(envs)  # innermost: the raw rewards
    envs = vector_wrappers.ClipAction(envs)
    envs = vector_wrappers.NormalizeObservation(envs)
    envs = vector_wrappers.NormalizeReward(envs)
    envs.reset(seed=1)
    envs.action_space.seed(1)
    ends, lengths, raw_returns = np.zeros(2, dtype=int), np.zeros(2, dtype=int), np.zeros(2)
    # Gymnasium's default autoreset: the step after an episode end is the reset (reward 0,
    # zero reward terms), and is not part of either episode.
    just_reset = np.zeros(2, dtype=bool)
    episodes = 0
    while ends.min() < 2:
        # Far outside the box: ClipAction must bring it back.
        obs, rewards, terminated, truncated, infos = envs.step(3 * envs.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
        lengths += ~just_reset
        # The env's own terms, unnormalised ("_name" entries are the vector env's masks).
        raw_returns += sum(v for k, v in infos["reward_terms"].items() if not k.startswith("_"))
        done = terminated | truncated
        if done.any():
            assert infos["_episode"].tolist() == done.tolist()
            for i in np.flatnonzero(done):
                assert infos["episode"]["l"][i] == lengths[i]
                assert infos["episode"]["r"][i] == pytest.approx(raw_returns[i], abs=1e-6)
                episodes += 1
        lengths[done], raw_returns[done] = 0, 0.0
        ends += done
        just_reset = done
    assert episodes >= 4
    envs.close()


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_sb3_vec_envs_run_through_episode_ends(vec_env_cls) -> None:
    venv = make_vec_env("quadenv:QuadImpact-v0", n_envs=2, seed=0, vec_env_cls=vec_env_cls,
                        env_kwargs={"max_episode_steps": SHORT_EPISODE})
    venv.reset()
    venv.action_space.seed(0)
    ends = np.zeros(2, dtype=int)
    episodes, truncations = [], 0
    for _ in range(800):
        actions = np.stack([venv.action_space.sample() for _ in range(2)])
        obs, rewards, dones, infos = venv.step(actions)
        assert obs.shape == (2, 59) and np.all(np.isfinite(rewards))
        for i in np.flatnonzero(dones):
            assert infos[i]["terminal_observation"].shape == (59,)
            episodes.append(infos[i]["episode"])  # SB3's Monitor, added by make_vec_env
            truncations += infos[i]["TimeLimit.truncated"]
        ends += dones
        if ends.min() >= 2:
            break
    assert ends.min() >= 2, f"episodes ended per env: {ends}"
    assert all(e["l"] > 0 and np.isfinite(e["r"]) for e in episodes)
    assert 0 < truncations < len(episodes)  # falls and time limits both crossed
    venv.close()


def test_api_surface_other_codebases_touch() -> None:
    env = gym.make("quadenv:QuadImpact-v0")
    assert env.spec.id == "QuadImpact-v0"
    assert env.spec.max_episode_steps is None  # the env truncates itself after 20 s
    assert env.unwrapped.max_episode_steps == quadenv.MAX_EPISODE_STEPS == 834
    assert env.metadata["render_fps"] == pytest.approx(500 / 12) == 1 / env.unwrapped.dt
    sample = env.action_space.sample()
    assert sample.dtype == np.float32 and env.action_space.contains(sample)

    # Pickling the wrapped env (how subprocess workers and some runners ship it) keeps the
    # wrappers, the spec and the behaviour.
    clone = pickle.loads(pickle.dumps(env))
    assert clone.spec == env.spec and clone.unwrapped.max_episode_steps == 834
    a, _ = env.reset(seed=5)
    b, _ = clone.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    clone.close()

    wrapped = gym.wrappers.RecordEpisodeStatistics(gym.wrappers.ClipAction(
        gym.make("quadenv:QuadImpact-v0", max_episode_steps=SHORT_EPISODE)))
    obs, _ = wrapped.reset(seed=2)
    total, steps = 0.0, 0
    while True:
        assert obs.dtype == np.float32 and wrapped.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = wrapped.step(np.zeros(12, np.float32))
        total += reward
        steps += 1
        if terminated or truncated:
            break
    assert info["episode"]["l"] == steps == SHORT_EPISODE
    assert info["episode"]["r"] == pytest.approx(total)
    assert info["episode"]["t"] >= 0
    wrapped.close()
    env.close()
