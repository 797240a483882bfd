"""One timed PPO run of the main job with the code of the tree it runs in (a child process of
``bench_training.py``; run with that tree as cwd and ``PYTHONPATH``).

    python PATH/benchmarks/train_child.py [--rollouts 2] [--n-steps N] [--vec-env dummy]
                                          [--n-envs N]

Builds the run as ``train_rl.py`` with no options would (the tree's own
``agents.train_cli.parse_args`` / ``config_from_args``: env, arm, curriculum, base action,
n_envs, vec_env, PPO hyperparameters from its ``TrainConfig`` and ``ALGO_DEFAULTS``), with the
tree's own ``agents.factory`` (``make_training_env``, ``normalize``), torch at one thread as
``agents.training.train`` sets it; then one warm-up rollout + update and ``--rollouts``
timed rollouts + updates, no evaluation, no checkpoints. Prints one JSON line: env steps/s
in all and while collecting, CPU ms per env step (this process and its env workers: on a
busy machine the steadier figure), simulated seconds per env step (the env's ``dt``) and
the settings used. Imports only what every version of the project has (older trees lack some
config fields: only their own defaults are used, overrides go through ``hyperparams``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time


def cpu_seconds(venv) -> float:
    """CPU seconds (user + system) used so far by this process and, for a
    ``SubprocVecEnv``, its env workers (Linux ``/proc``; the workers' share is 0 elsewhere)."""
    total = time.process_time()
    for proc in getattr(venv, "processes", []):
        try:
            fields = open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=2)
    parser.add_argument("--n-steps", type=int, default=None,
                        help="PPO n_steps per env (None: the tree's default)")
    parser.add_argument("--vec-env", default=None, help="None: the tree's default")
    parser.add_argument("--n-envs", type=int, default=None, help="None: the tree's default")
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.utils import set_random_seed

    from agents.factory import ALGORITHMS, POLICIES, make_training_env, normalize
    from agents.train_cli import config_from_args, parse_args

    cli = ["--no-progress-bar"]
    if args.vec_env is not None:
        cli += ["--vec-env", args.vec_env]
    if args.n_envs is not None:
        cli += ["--n-envs", str(args.n_envs)]
    config, _ = config_from_args(parse_args(cli))
    if args.n_steps is not None:
        config = dataclasses.replace(config, hyperparams={**config.hyperparams,
                                                          "n_steps": args.n_steps})
    kwargs = config.algo_kwargs()
    set_random_seed(config.seed)
    torch.set_num_threads(1)  # as agents.training.train
    venv = make_training_env(config, difficulty=config.difficulty_at(0))
    dt = float(venv.get_attr("dt", [0])[0])
    vecnormalize = normalize(venv, config)
    model = ALGORITHMS[config.algo](POLICIES.get(config.algo, "MlpPolicy"), vecnormalize,
                                    seed=config.seed, device="cpu", **kwargs)
    model.set_logger(Logger(None, []))  # SB3's default makes a temp folder per model

    class Timer(BaseCallback):
        """Wall seconds spent collecting rollouts."""

        def __init__(self) -> None:
            super().__init__()
            self.collect, self._start = 0.0, 0.0

        def _on_rollout_start(self) -> None:
            self._start = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect += time.perf_counter() - self._start

        def _on_step(self) -> bool:
            return True

    per_rollout = kwargs["n_steps"] * config.n_envs
    model.learn(per_rollout)  # warm-up: compiled kernels, first resets, torch's first pass
    timer = Timer()
    load = os.getloadavg()[0]
    start, cpu = time.perf_counter(), cpu_seconds(venv)
    model.learn(per_rollout * args.rollouts, callback=timer, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - start, cpu_seconds(venv) - cpu
    venv.close()
    steps = per_rollout * args.rollouts
    print(json.dumps({
        "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
        "collect_steps_per_s": steps / timer.collect, "sim_dt_s": dt,
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "load_1min_before": load,
        "settings": {"env_id": config.env_id, "arm": config.channel, "n_envs": config.n_envs,
                     "vec_env": getattr(config, "vec_env", "subproc"),
                     "curriculum": config.curriculum, "env_kwargs": config.env_kwargs,
                     "algo": config.algo, "n_steps": kwargs["n_steps"],
                     "batch_size": kwargs.get("batch_size"),
                     "n_epochs": kwargs.get("n_epochs")}}))


if __name__ == "__main__":
    main()
