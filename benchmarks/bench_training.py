"""Training throughput on this machine: PPO env steps per second in each worker layout.

    python benchmarks/bench_training.py [--env QuadImpact-v0] [--rollouts 3] [--n-steps 1024]

Layouts, measured one after the other in this run (the same env, PPO settings and
``--rollouts`` rollouts + updates each, after one warm-up rollout):

(a) one run, one env in its own process (``DummyVecEnv``);
(b) one run, two ``SubprocVecEnv`` workers (the parent runs the policy);
(c) two independent runs side by side, one env each (how a study runs its seeds);
(d) one run, four envs stepped in its own process (``DummyVecEnv``): one policy forward
    pass per four env steps;
(e) two independent runs side by side, (d) each;
(f) (a) with each PPO batch size of ``--batch-sizes``: the learner's share of the wall time.

Each layout reports env steps per second in all (collection + updates), the collection
rate alone and the learner's share. No evaluation runs here (``train_rl.py`` evaluates in
its own process, ``agents.callbacks.HeldOutEvalCallback``). Writes
``results/bench_training.{json,md}``. Targets (issue 13): >= 1000 env steps/s in all on
2 cores as the study runs; >= 700 for one training run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from agents.rollout import SPAWN
from estimator.fileio import atomic_path

TARGET_STUDY = 1000.0
TARGET_SINGLE = 700.0


def measure(env_id: str, n_envs: int, n_steps: int, batch_size: int, rollouts: int,
            seed: int = 0, vec_env: str = "subproc") -> dict:
    """PPO on ``n_envs`` envs: wall seconds of ``rollouts`` rollouts + updates, and how
    they split into collection and learning."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    from agents.config import TrainConfig
    from agents.factory import make_training_env, normalize

    torch.set_num_threads(1)
    config = TrainConfig(env_id=env_id, n_envs=n_envs, seed=seed, vec_env=vec_env,
                         hyperparams={"n_steps": n_steps, "batch_size": batch_size})

    class Timer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.collect, self._start = 0.0, 0.0

        def _on_rollout_start(self) -> None:
            self._start = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect += time.perf_counter() - self._start

        def _on_step(self) -> bool:
            return True

    venv = normalize(make_training_env(config), config)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", **config.algo_kwargs())
    model.set_logger(Logger(None, []))  # SB3's default makes an empty temp folder per model
    per_rollout = n_steps * n_envs
    model.learn(per_rollout)  # warm-up: compiled kernels, first resets
    timer = Timer()
    start = time.perf_counter()
    model.learn(per_rollout * rollouts, callback=timer, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    venv.close()
    steps = per_rollout * rollouts
    return {"steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "collect_steps_per_s": steps / timer.collect,
            "learner_share": max(0.0, 1.0 - timer.collect / wall)}


def _side_by_side_worker(args: tuple, barrier, results) -> None:
    barrier.wait()
    results.put(measure(*args))


def measure_side_by_side(n_runs: int, env_id: str, n_steps: int, batch_size: int,
                         rollouts: int, envs_per_run: int = 1) -> dict:
    """``n_runs`` independent runs at once, ``envs_per_run`` in-process envs each; their
    rates summed."""
    barrier, results = SPAWN.Barrier(n_runs), SPAWN.Queue()
    procs = [SPAWN.Process(target=_side_by_side_worker,
                           args=((env_id, envs_per_run, n_steps, batch_size, rollouts, seed,
                                  "dummy"), barrier, results))
             for seed in range(n_runs)]
    for proc in procs:
        proc.start()
    runs = [results.get() for _ in procs]
    for proc in procs:
        proc.join()
    return {"steps": sum(r["steps"] for r in runs),
            "steps_per_s": sum(r["steps_per_s"] for r in runs),
            "collect_steps_per_s": sum(r["collect_steps_per_s"] for r in runs),
            "learner_share": sum(r["learner_share"] for r in runs) / n_runs,
            "per_run_steps_per_s": [r["steps_per_s"] for r in runs]}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="QuadImpact-v0")
    parser.add_argument("--rollouts", type=int, default=3)
    parser.add_argument("--n-steps", type=int, default=1024,
                        help="PPO n_steps per env (the default config has 2048)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--batch-sizes", type=int, nargs="*", default=[64, 256, 1024])
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if min(args.rollouts, args.n_steps, args.batch_size) < 1:
        parser.error("--rollouts, --n-steps and --batch-size must be >= 1")

    start = time.perf_counter()
    common = (args.n_steps, args.batch_size, args.rollouts)
    rows = {
        "(a) one run, one env in-process": measure(args.env, 1, *common),
        "(b) one run, 2 SubprocVecEnv workers": measure(args.env, 2, *common),
        "(c) 2 independent runs side by side": measure_side_by_side(2, args.env, *common),
        "(d) one run, 4 envs in-process (DummyVecEnv)": measure(
            args.env, 4, *common, vec_env="dummy"),
        "(e) 2 independent runs side by side, 4 in-process envs each": measure_side_by_side(
            2, args.env, *common, envs_per_run=4),
    }
    batch_rows = {size: measure(args.env, 1, args.n_steps, size, args.rollouts)
                  for size in args.batch_sizes}
    single = rows["(a) one run, one env in-process"]["steps_per_s"]
    best_single = max(row["steps_per_s"] for name, row in rows.items()
                      if "one run" in name)
    study = max(row["steps_per_s"] for name, row in rows.items() if "independent" in name)
    verdicts = {
        "study layout": f"{study:.0f} env steps/s in all (>= {TARGET_STUDY:.0f}) "
                        f"{'met' if study >= TARGET_STUDY else 'MISSED'}",
        "one run": f"{best_single:.0f} env steps/s (>= {TARGET_SINGLE:.0f}) "
                   f"{'met' if best_single >= TARGET_SINGLE else 'MISSED'}",
    }
    machine = f"{platform.machine()}, {os.cpu_count()} cores"
    lines = [
        "# bench_training", "",
        f"`python benchmarks/bench_training.py --env {args.env} --rollouts {args.rollouts} "
        f"--n-steps {args.n_steps}`; machine: {machine}; PPO (the project's defaults, "
        f"n_steps {args.n_steps} per env, batch {args.batch_size}), torch 1 thread per "
        f"process; {args.rollouts} rollouts + updates per layout after a warm-up; no "
        "evaluation. Wall time of the benchmark: "
        f"{time.perf_counter() - start:.0f} s.", "",
        "| layout | env steps/s in all | collecting only | learner share | vs (a) |",
        "|---|---|---|---|---|",
    ]
    for name, row in rows.items():
        lines.append(f"| {name} | {row['steps_per_s']:.0f} | "
                     f"{row['collect_steps_per_s']:.0f} | {100 * row['learner_share']:.1f} % | "
                     f"{row['steps_per_s'] / single:.2f}x |")
    lines += ["", "PPO batch size, layout (a) (n_epochs 5; f):", "",
              "| batch size | env steps/s in all | learner share |", "|---|---|---|"]
    for size, row in batch_rows.items():
        lines.append(f"| {size} | {row['steps_per_s']:.0f} | "
                     f"{100 * row['learner_share']:.1f} % |")
    lines += ["", "targets:", *(f"- {k}: {v}" for k, v in verdicts.items())]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    payload = {"env": args.env, "machine": machine, "layouts": rows,
               "batch_sizes": {str(k): v for k, v in batch_rows.items()},
               "verdicts": verdicts}
    with atomic_path(args.out_dir / "bench_training.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=2))
    with atomic_path(args.out_dir / "bench_training.md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
