"""Training envs return only the ``info`` entries training reads.

The envs' ``info`` holds ~20 entries, many of them per-tick arrays (contact ticks, forces,
event counts: ~3.5 kB pickled with the reset info SB3's ``SubprocVecEnv`` sends along with
every step). A ``SubprocVecEnv`` worker pickles it for the pipe on every env step and the
training process unpickles it, and ``DummyVecEnv`` deep-copies it; nothing in a training
run reads more than a few entries. ``TrainingInfoFilter`` sits outside ``Monitor`` (SB3's
``make_vec_env`` ``wrapper_class``) in each training env and drops the rest before they
leave the env. Evaluations run their own, unwrapped envs (``agents.rollout.run_episode``
reads ``x_position``, forces and contact ticks) and are not affected.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

# What a training run reads from a step's info: Monitor's episode record ("episode", at an
# episode's end; ep_info_buffer), and "is_success" (Monitor's info_keywords and SB3's
# ep_success_buffer). SB3's vec envs add "TimeLimit.truncated" and "terminal_observation"
# after the env's step, so those reach it whatever the env returns.
TRAINING_INFO_KEYS = ("episode", "is_success")


class TrainingInfoFilter(gym.Wrapper):
    """Keeps only ``keep`` in the ``info`` of ``step`` and ``reset``.

    Args:
        env: a training env (wrapped in SB3's ``Monitor`` if ``"episode"`` is to survive).
        keep: the info keys kept (default ``TRAINING_INFO_KEYS``); the others are dropped.
    """

    def __init__(self, env: gym.Env, keep: tuple[str, ...] = TRAINING_INFO_KEYS) -> None:
        super().__init__(env)
        self.keep = tuple(keep)

    def _filtered(self, info: dict[str, Any]) -> dict[str, Any]:
        return {key: info[key] for key in self.keep if key in info}

    def step(self, action) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._filtered(info)

    def reset(self, **kwargs) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, self._filtered(info)
