"""Training throughput per algorithm on the event env: PPO against the pilots' RecurrentPPO
and TQC, one after the other in this run.

    python benchmarks/bench_algos.py [--steps 4096] [--algos ppo recurrent_ppo tqc]

Each algorithm trains as the study's runs do (``QuadImpactEvents-v0``, estimated arm, one
env in the training process, the residual on the best blind constant of mixed
(``agents.config.best_blind_action``), the project's settings
``agents.config.ALGO_DEFAULTS``, torch 1 thread): a warm-up of ``--steps`` env steps (past
TQC's ``learning_starts``, so its gradient steps are in the timed part), then ``--steps``
more, timed. No evaluation. Writes ``results/bench_algos.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from estimator.fileio import atomic_path

ALGOS = ("ppo", "recurrent_ppo", "tqc")


def measure(algo: str, steps: int, seed: int = 0) -> dict:
    """Env steps per second of ``algo`` over ``steps`` timed steps, after a warm-up."""
    import torch
    from stable_baselines3.common.logger import Logger

    from agents.config import TrainConfig, best_blind_action
    from agents.factory import ALGORITHMS, POLICIES, make_training_env, normalize

    torch.set_num_threads(1)
    config = TrainConfig(algo=algo, env_id="QuadImpactEvents-v0", channel="estimated",
                         n_envs=1, seed=seed, vec_env="dummy",
                         env_kwargs={"base_action": list(best_blind_action("mixed"))})
    venv = normalize(make_training_env(config), config)
    model = ALGORITHMS[algo](POLICIES.get(algo, "MlpPolicy"), venv, seed=seed, device="cpu",
                             **config.algo_kwargs())
    model.set_logger(Logger(None, []))  # SB3's default makes an empty temp folder per model
    model.learn(steps)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    venv.close()
    return {"steps": steps, "wall_s": wall, "steps_per_s": steps / wall}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=4096,
                        help="timed env steps per algorithm (and as many to warm up)")
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be >= 1")
    start = time.perf_counter()
    rows = {algo: measure(algo, args.steps) for algo in args.algos}
    reference = rows[args.algos[0]]["steps_per_s"]
    machine = f"{platform.machine()}, {os.cpu_count()} cores"
    lines = ["# bench_algos", "",
             f"`python benchmarks/bench_algos.py --steps {args.steps}`; machine: {machine}; "
             "QuadImpactEvents-v0, estimated arm, one env in-process, the project's settings "
             f"per algorithm; wall time {time.perf_counter() - start:.0f} s.", "",
             f"| algorithm | env steps/s | vs {args.algos[0]} |", "|---|---|---|"]
    lines += [f"| {algo} | {row['steps_per_s']:.0f} | {row['steps_per_s'] / reference:.2f}x |"
              for algo, row in rows.items()]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out_dir / "bench_algos.json") as tmp:
        tmp.write_text(json.dumps({"machine": machine, "steps": args.steps, "algos": rows},
                                  indent=2))
    with atomic_path(args.out_dir / "bench_algos.md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
