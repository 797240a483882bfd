"""Held-out evaluations in their own process: the training process saves a policy snapshot
and goes on collecting; a worker scores it on the validation courses.

An evaluation is up to ``eval_episodes`` x 800 env steps; run inline, collection stops for
that long. A one-env training run leaves the second core idle while it collects, which is
where the evaluation runs now.
"""

from __future__ import annotations

import json
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym

from agents.rollout import SPAWN, validation_summary

_ENVS: dict[str, gym.Env] = {}  # in a worker: one env per (env_id, kwargs), kept


def evaluate_folder(env_id: str, env_kwargs: dict, algo: str, folder: str, episodes: int,
                    levels: tuple[int, ...] = ()) -> dict:
    """The deterministic policy saved in ``folder`` (model + VecNormalize statistics) on
    the validation courses (``agents.rollout.validation_summary``'s dict, at ``levels`` on
    a ladder env). Plain arguments, so it runs in a worker process."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.factory import ALGORITHMS, MODEL_FILE, VECNORM_FILE
    from agents.policy import DeterministicPolicy, spaces_only

    torch.set_num_threads(1)
    key = json.dumps([env_id, env_kwargs], sort_keys=True)
    if key not in _ENVS:
        _ENVS[key] = gym.make(f"quadenv:{env_id}", **env_kwargs)
    env = _ENVS[key]
    folder = Path(folder)
    model = ALGORITHMS[algo].load(folder / MODEL_FILE, device="cpu")
    stats = VecNormalize.load(str(folder / VECNORM_FILE), DummyVecEnv([spaces_only(env)]))
    stats.training, stats.norm_reward = False, False

    policy = DeterministicPolicy(model, stats.normalize_obs)
    return validation_summary(env, policy, episodes, tuple(levels))


class EvalWorker:
    """One evaluation process; evaluations run one at a time, in submission order."""

    def __init__(self) -> None:
        self._pool = ProcessPoolExecutor(1, mp_context=SPAWN)

    def submit(self, env_id: str, env_kwargs: dict, algo: str, folder: Path,
               episodes: int, levels: tuple[int, ...] = ()) -> Future:
        return self._pool.submit(evaluate_folder, env_id, env_kwargs, algo, str(folder),
                                 episodes, tuple(levels))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=False)
