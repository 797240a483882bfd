"""The training envs' info filter (agents.info_filter) on the real event env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

from agents.config import TrainConfig
from agents.factory import make_training_env, normalize
from agents.info_filter import TRAINING_INFO_KEYS, TrainingInfoFilter

# Keys SB3's vec envs add after the env's step.
VEC_ENV_KEYS = {"TimeLimit.truncated", "terminal_observation"}


def test_the_filter_keeps_only_its_keys_on_step_and_reset() -> None:
    env = TrainingInfoFilter(gym.make("quadenv:QuadImpactEvents-v0", course_length=1.5),
                             keep=("is_success", "x_position", "no such key"))
    _, info = env.reset(seed=0)
    assert set(info) == {"is_success", "x_position"}
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert set(info) == {"is_success", "x_position"}
    assert isinstance(info["x_position"], float)
    env.close()


def test_training_envs_return_what_training_reads_and_ppo_still_counts_episodes() -> None:
    config = TrainConfig(env_id="QuadImpactEvents-v0", n_envs=2, vec_env="dummy", seed=1,
                         hyperparams={"n_steps": 96, "batch_size": 64, "n_epochs": 1},
                         env_kwargs={"course_length": 1.1})
    venv = make_training_env(config)
    assert venv.env_is_wrapped(TrainingInfoFilter) == [True, True]
    assert venv.get_attr("layout", [0])[0] is not None  # attributes reach the env
    venv.reset()
    action = np.zeros((2, *venv.action_space.shape), np.float32)
    ends = []
    for _ in range(200):
        _, _, dones, infos = venv.step(action)
        for done, info in zip(dones, infos, strict=True):
            assert set(info) <= set(TRAINING_INFO_KEYS) | VEC_ENV_KEYS
            assert "is_success" in info
            if done:
                ends.append(info)
        if len(ends) >= 2:
            break
    assert ends and all({"episode", "terminal_observation"} <= set(e) for e in ends)
    assert all(set(e["episode"]) >= {"r", "l", "t"} for e in ends)
    model = PPO("MlpPolicy", normalize(venv, config), seed=1, device="cpu",
                **config.algo_kwargs())
    model.learn(192)
    assert len(model.ep_info_buffer) >= 1 and len(model.ep_success_buffer) >= 1
    venv.close()
