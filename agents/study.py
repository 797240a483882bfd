"""Does the sensor-free impact estimate help a policy? The impact-channel ablation.

    quadimpact-study [--seeds 3] [--timesteps 100000] [--out results/study]
                           [--runs runs/study] [--workers 2] [--ray ADDRESS|auto]

Trains PPO on the mixed course for impact_obs in {none, estimated, true}, ``--seeds`` seeds
each with the same budget, then evaluates every run's best policy on the same held-out
courses, beside the zero-action nominal gait and, for the "estimated" runs, the same
policies with their impact channel zeroed at test time (what they lose without it). Writes
``results.json``, ``results.md`` (mean +- std over seeds) and ``learning_curves.png``.

Runs are independent tasks: local processes by default (``--workers`` at a time, one env
each), or Ray tasks on an existing cluster with ``--ray ADDRESS`` (``pip install
quadimpact[ray]``). A finished run (its ``summary.json`` exists) is not trained again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agents.config import TrainConfig
from agents.rollout import TEST_SEED_BASE
from estimator.fileio import atomic_path

METRICS = ("success_rate", "fall_rate", "distance_m", "time_to_cross_s", "peak_impact_n")
# Workers start fresh: forking a parent that has loaded torch or numba can deadlock.
SPAWN = multiprocessing.get_context("spawn")
# The impact channels compared (the std block of "estimated_with_std" is not an arm).
STUDY_ARMS = ("estimated", "true", "none")


def study_configs(seeds: int, timesteps: int, env_id: str = "QuadImpact-v0",
                  eval_episodes: int = 10, **overrides) -> list[TrainConfig]:
    """One config per (impact_obs, seed), equal budgets; one env per run (runs run in
    parallel instead)."""
    return [TrainConfig(env_id=env_id, impact_obs=mode, seed=seed, timesteps=timesteps,
                        n_envs=1, eval_freq=max(timesteps // 5, 1), eval_episodes=eval_episodes,
                        checkpoint_freq=max(timesteps // 2, 1), **overrides)
            for mode in STUDY_ARMS for seed in range(seeds)]


def run_name(config: TrainConfig) -> str:
    return f"{config.impact_obs}-s{config.seed}"


def study_task(config_dict: dict, run_dir: str, final_episodes: int) -> dict:
    """Train one run (unless finished) and evaluate its best policy on the final courses.

    Takes and returns plain data, so it can run in a process pool or as a Ray task.
    """
    from agents.evaluate import evaluate_policy
    from agents.rollout import summarise
    from agents.training import train

    config = TrainConfig(**config_dict)
    run = Path(run_dir)
    if not (run / "summary.json").is_file():
        train(config, run)
    summary = json.loads((run / "summary.json").read_text())
    evals = {"policy": summarise(evaluate_policy(
        run, config.env_id, final_episodes, nominal=False, first_seed=TEST_SEED_BASE)["policy"])}
    if config.impact_obs == "estimated":
        evals["impact_zeroed"] = summarise(evaluate_policy(
            run, config.env_id, final_episodes, mask_impact=True, nominal=False,
            first_seed=TEST_SEED_BASE)["policy"])
    curve = json.loads((run / "evaluations.json").read_text())
    return {"name": run_name(config), "config": config_dict, "train": summary,
            "final": evals, "curve": curve}


def nominal_task(env_id: str, env_kwargs: dict, episodes: int) -> dict:
    """The zero-action nominal gait on the final courses."""
    from agents.evaluate import evaluate_nominal
    from agents.rollout import summarise

    return summarise(evaluate_nominal(f"quadenv:{env_id}", episodes, **env_kwargs))


def run_local(tasks: Iterable[tuple[Callable, tuple]], workers: int) -> list:
    with ProcessPoolExecutor(workers, mp_context=SPAWN) as pool:
        futures = [pool.submit(fn, *args) for fn, args in tasks]
        return [f.result() for f in futures]


def run_ray(tasks: Iterable[tuple[Callable, tuple]], address: str) -> list:
    """The tasks as Ray tasks (one CPU each) on the cluster at ``address`` ("auto": the one
    this machine belongs to)."""
    try:
        import ray
    except ImportError:
        raise SystemExit("--ray needs Ray: pip install 'quadimpact[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    remote = {}
    refs = []
    for fn, args in tasks:
        remote.setdefault(fn, ray.remote(num_cpus=1)(fn))
        refs.append(remote[fn].remote(*args))
    return ray.get(refs)


def aggregate(results: list[dict], nominal: dict) -> dict:
    """Mean and std over seeds of each metric, per impact_obs (and the zeroed ablation)."""
    groups: dict[str, list[dict]] = {}
    for r in results:
        mode = r["config"]["impact_obs"]
        for kind, summary in r["final"].items():
            key = mode if kind == "policy" else f"{mode}, impact zeroed at test"
            groups.setdefault(key, []).append(summary)
    table = {}
    for key, summaries in groups.items():
        row = {}
        for metric in METRICS:
            values = [s[metric] for s in summaries if s[metric] is not None]
            row[metric] = {"mean": float(np.mean(values)) if values else None,
                           "std": float(np.std(values)) if values else None,
                           "n": len(values)}
        table[key] = row
    table["nominal gait"] = {m: {"mean": nominal[m], "std": 0.0, "n": 1} for m in METRICS}
    return table


def markdown(table: dict, seeds: int, episodes: int, timesteps: int) -> str:
    head = ("| impact_obs | success | falls | distance (m) | time to cross (s) | "
            "peak impact (N) |")
    lines = [f"PPO, {timesteps} steps per run, {seeds} seeds; mean +- std over seeds of each "
             f"run's best policy on {episodes} held-out mixed courses (difficulty 1).", "",
             head, "|---|---|---|---|---|---|"]
    for key, row in table.items():
        cells = []
        for metric, fmt in zip(METRICS, ("{:.2f}", "{:.2f}", "{:.2f}", "{:.1f}", "{:.0f}"),
                               strict=True):
            m, s = row[metric]["mean"], row[metric]["std"]
            cells.append("-" if m is None else f"{fmt.format(m)} +- {fmt.format(s)}")
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_curves(results: list[dict], nominal: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for mode, color in zip(STUDY_ARMS, ("tab:blue", "tab:orange", "tab:green"), strict=True):
        curves = [r["curve"] for r in results if r["config"]["impact_obs"] == mode]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        steps = np.array([curves[0][i]["timesteps"] for i in range(n)])
        for ax, metric in zip(axes, ("success_rate", "distance_m"), strict=True):
            values = np.array([[c[i][metric] for i in range(n)] for c in curves])
            mean, std = values.mean(0), values.std(0)
            ax.plot(steps, mean, color=color, label=f"{mode} ({len(curves)} seeds)")
            ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2)
    for ax, metric, label in zip(axes, ("success_rate", "distance_m"),
                                 ("success rate", "distance (m)"), strict=True):
        ax.axhline(nominal[metric], color="gray", ls="--", label="nominal gait")
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{label}, held-out courses")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("PPO on the mixed course: impact channel from currents, from PyBullet, or none")
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)


def run_study(configs: list[TrainConfig], runs_dir: Path, out: Path, final_episodes: int,
              workers: int = 2, ray_address: str | None = None) -> dict:
    runs_dir = Path(runs_dir)
    first = configs[0]
    tasks = [(study_task, (dataclasses.asdict(c), str(runs_dir / run_name(c)), final_episodes))
             for c in configs]
    nominal_kwargs = {"difficulty": first.difficulty, **first.env_kwargs}
    tasks.append((nominal_task, (first.env_id, nominal_kwargs, final_episodes)))
    outputs = run_ray(tasks, ray_address) if ray_address else run_local(tasks, workers)
    results, nominal = outputs[:-1], outputs[-1]
    table = aggregate(results, nominal)
    seeds = len({c.seed for c in configs})
    payload = {"table": table, "nominal": nominal, "runs": results,
               "final_episodes": final_episodes, "first_seed": TEST_SEED_BASE}
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "results.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=2))
    text = markdown(table, seeds, final_episodes, first.timesteps)
    with atomic_path(out / "results.md") as tmp:
        tmp.write_text(text + "\n")
    plot_curves(results, nominal, out / "learning_curves.png")
    print(text)
    return payload


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--final-episodes", type=int, default=30,
                        help="held-out courses for each run's final evaluation")
    parser.add_argument("--out", type=Path, default=Path("results/study"))
    parser.add_argument("--runs", type=Path, default=Path("runs/study"))
    parser.add_argument("--workers", type=int, default=2, help="local processes at a time")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run as Ray tasks on the cluster at ADDRESS ('auto' to find it)")
    args = parser.parse_args(argv)
    if min(args.seeds, args.timesteps, args.final_episodes, args.workers) < 1:
        parser.error("--seeds, --timesteps, --final-episodes and --workers must be >= 1")
    run_study(study_configs(args.seeds, args.timesteps), args.runs, args.out,
              args.final_episodes, args.workers, args.ray)


if __name__ == "__main__":
    main()
