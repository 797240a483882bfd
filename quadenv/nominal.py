"""How the nominal trot (zero action) does on each terrain, on held-out seeded courses.

    python -m quadenv.nominal [--episodes 30] [--difficulty 1.0] [--workers 2] [--out DIR]

Prints a markdown table per terrain (success rate, falls, distance, time to cross, true
impact forces, the in-env estimator's contact agreement and F1 against PyBullet) and, with
``--out``, writes ``nominal.json``. Course seeds are ``TEST_SEED_BASE + i``, the held-out
range that training and model selection never use.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym

from estimator.fileio import atomic_path
from quadenv import ENV_IDS
from quadenv.rollout import TEST_SEED_BASE, episode_rows, run_episode, summarise, zero_policy

# Workers start fresh: forking a parent that has loaded torch or numba can deadlock.
SPAWN = multiprocessing.get_context("spawn")


def evaluate_terrain(env_id: str, episodes: int, difficulty: float) -> list:
    env = gym.make(env_id, difficulty=difficulty)
    policy = zero_policy(env.action_space)
    stats = [run_episode(env, policy, TEST_SEED_BASE + i) for i in range(episodes)]
    env.close()
    return stats


def markdown_table(results: dict[str, dict]) -> str:
    lines = ["| env | success | falls | distance (m) | time to cross (s) | mean / peak impact "
             "(N) | contact agreement | contact F1 |", "|---|---|---|---|---|---|---|---|"]
    for env_id, s in results.items():
        cross = f"{s['time_to_cross_s']:.1f}" if s["time_to_cross_s"] is not None else "-"
        lines.append(
            f"| {env_id} | {s['success_rate']:.2f} | {s['fall_rate']:.2f} | "
            f"{s['distance_m']:.2f} | {cross} | {s['mean_impact_n']:.0f} / "
            f"{s['peak_impact_n']:.0f} | {s['contact_agreement']:.3f} | {s['contact_f1']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--difficulty", type=float, default=1.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.workers < 1 or not 0 <= args.difficulty <= 1:
        parser.error("need --episodes >= 1, --workers >= 1 and --difficulty in [0, 1]")
    env_ids = [f"quadenv:{env_id}" for env_id in ENV_IDS]
    with ProcessPoolExecutor(args.workers, mp_context=SPAWN) as pool:
        runs = list(pool.map(evaluate_terrain, env_ids, [args.episodes] * len(env_ids),
                             [args.difficulty] * len(env_ids)))
    results = {env_id.split(":")[1]: summarise(stats) for env_id, stats in zip(env_ids, runs,
                                                                                strict=True)}
    print(f"nominal trot (zero action), difficulty {args.difficulty}, {args.episodes} "
          f"held-out courses per env\n")
    print(markdown_table(results))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        payload = {"difficulty": args.difficulty, "summary": results,
                   "episodes": {env_id.split(":")[1]: episode_rows(stats)
                                for env_id, stats in zip(env_ids, runs, strict=True)}}
        with atomic_path(args.out / "nominal.json") as tmp:
            tmp.write_text(json.dumps(payload, indent=2))


if __name__ == "__main__":
    main()
