"""Speed of ``QuadImpactEnv``: simulated seconds per wall second, side by side in one run.

    python benchmarks/bench_env.py [--steps 400] [--repeats 3] [--terrain flat mixed]

(a) one env in this process, per terrain, for impact_obs = "estimated", "true" and "none":
    env steps per second and the real-time factor (simulated s per wall s), with the
    estimator's share of step time, timed inside the env (its ``ImpactEstimator.run``
    calls; the estimator runs in every mode, for ``info``);
(b) two SB3 ``SubprocVecEnv`` workers ("estimated", the last terrain), total throughput;
(c) two independent processes, one env each, stepping side by side (how a study's runs
    share the machine), total throughput.

The course is 50 m long here, so that no episode ends at the finish line.

Each figure is the median over ``--repeats`` runs of ``--steps`` zero-action steps after a
warm-up; episodes that end are reset (reset time is counted in (b), not in (a)).
Targets: >= 10x real time with the estimator on, estimator <= 25 % of step time.
The table, the worker throughput and the verdicts also go to ``results/bench_env.json`` and
``results/bench_env.md`` (``--out-dir``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from estimator.fileio import atomic_path

TARGET_REALTIME = 10.0
TARGET_ESTIMATOR_SHARE = 0.25


def time_single(impact_obs: str, terrain: str, steps: int, seed: int) -> tuple[float, float]:
    """(wall seconds per step, seconds per step inside the estimator)."""
    from quadenv.env import QuadImpactEnv

    env = QuadImpactEnv(terrain=terrain, impact_obs=impact_obs, course_length=50.0)
    spent = [0.0]
    run = env._estimator.run

    def timed_run(*args):
        start = time.perf_counter()
        out = run(*args)
        spent[0] += time.perf_counter() - start
        return out

    env._estimator.run = timed_run
    env.reset(seed=seed)
    action = np.zeros(12)
    for _ in range(20):  # warm-up (compiled kernels, caches)
        env.step(action)
    spent[0], total = 0.0, 0.0
    for _ in range(steps):
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    env.close()
    return total / steps, spent[0] / steps


def time_subproc(n_envs: int, terrain: str, steps: int, seed: int) -> float:
    """Wall seconds per vectorised step of ``n_envs`` SubprocVecEnv workers."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("quadenv:QuadImpact-v0", n_envs=n_envs, seed=seed,
                        vec_env_cls=SubprocVecEnv, env_kwargs={"terrain": terrain})
    venv.reset()
    action = np.zeros((n_envs, 12))
    for _ in range(20):
        venv.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(action)
    elapsed = time.perf_counter() - start
    venv.close()
    return elapsed / steps


def _independent_worker(terrain: str, steps: int, seed: int, barrier, results) -> None:
    from quadenv.env import QuadImpactEnv

    env = QuadImpactEnv(terrain=terrain, impact_obs="estimated", course_length=50.0)
    env.reset(seed=seed)
    action = np.zeros(12)
    for _ in range(20):
        env.step(action)
    barrier.wait()  # every worker warm, then all time together
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    results.put(steps / (time.perf_counter() - start))
    env.close()


def time_independent(n_procs: int, terrain: str, steps: int, seed: int) -> float:
    """Env steps per second in all of ``n_procs`` processes, each stepping its own env at
    the same time (how a study runs its seeds side by side): no pipes, no parent."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(n_procs), ctx.Queue()
    procs = [ctx.Process(target=_independent_worker,
                         args=(terrain, steps, seed + i, barrier, results))
             for i in range(n_procs)]
    for proc in procs:
        proc.start()
    rates = [results.get(timeout=600) for _ in procs]
    for proc in procs:
        proc.join()
    return float(sum(rates))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--terrain", nargs="+", default=["flat", "mixed"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out-dir", type=Path, default=Path("results"),
                        help="where bench_env.json and bench_env.md go")
    args = parser.parse_args(argv)
    if args.steps < 10 or args.repeats < 1 or args.workers < 1:
        parser.error("need --steps >= 10, --repeats >= 1, --workers >= 1")
    from quadenv.env import QuadImpactEnv

    step_time = QuadImpactEnv().dt
    machine = (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
               f"{args.steps} steps x {args.repeats} repeats, {step_time * 1e3:.0f} ms simulated "
               "per step")
    print(machine)
    rows = {}
    for terrain in args.terrain:
        for mode in ("estimated", "true", "none"):
            runs = [time_single(mode, terrain, args.steps, seed) for seed in range(args.repeats)]
            rows[terrain, mode] = (statistics.median(r[0] for r in runs),
                                   statistics.median(r[1] for r in runs))
    table = ["| terrain | impact_obs | env steps/s | real-time factor | estimator share of step |",
             "|---|---|---|---|---|"]
    records = []
    for (terrain, mode), (wall, est) in rows.items():
        table.append(f"| {terrain} | {mode} | {1 / wall:.0f} | {step_time / wall:.1f}x | "
                     f"{est / wall:.1%} |")
        records.append({"terrain": terrain, "impact_obs": mode, "steps_per_s": 1 / wall,
                        "realtime_factor": step_time / wall, "estimator_share": est / wall})
    print("\n" + "\n".join(table))
    verdicts = []
    for terrain in args.terrain:
        wall_est, est = rows[terrain, "estimated"]
        realtime, share = step_time / wall_est, est / wall_est
        verdicts.append(
            f"{terrain}: real time {realtime:.1f}x (>= {TARGET_REALTIME:g}x) "
            f"{'met' if realtime >= TARGET_REALTIME else 'MISSED'}, estimator share {share:.1%} "
            f"(<= {TARGET_ESTIMATOR_SHARE:.0%}) "
            f"{'met' if share <= TARGET_ESTIMATOR_SHARE else 'MISSED'}")
    terrain = args.terrain[-1]
    vec = statistics.median(time_subproc(args.workers, terrain, args.steps, seed)
                            for seed in range(args.repeats))
    total = args.workers / vec
    workers = (f"{args.workers} SubprocVecEnv workers ({terrain}, estimated): {total:.0f} env "
               f"steps/s in all, {total * step_time:.1f}x real time in all; "
               f"{total * rows[terrain, 'estimated'][0]:.2f}x one in-process env")
    independent = statistics.median(time_independent(args.workers, terrain, args.steps, seed)
                                    for seed in range(args.repeats))
    workers += (f"\n{args.workers} independent processes, one env each ({terrain}, "
                f"estimated), side by side: {independent:.0f} env steps/s in all, "
                f"{independent * rows[terrain, 'estimated'][0]:.2f}x one in-process env")
    print(f"\n{workers}")
    print("\ntargets:\n  " + "\n  ".join(verdicts))
    summary = {"machine": machine, "steps": args.steps, "repeats": args.repeats,
               "step_time_s": step_time, "rows": records, "workers": args.workers,
               "workers_terrain": terrain, "workers_steps_per_s": total,
               "independent_steps_per_s": independent, "verdicts": verdicts}
    markdown = [f"# bench_env\n\n{machine}\n", *table, "", workers, "",
                "targets:", *[f"- {v}" for v in verdicts]]
    write_results(args.out_dir, summary, "\n".join(markdown) + "\n")


def write_results(out_dir: Path, summary: dict, markdown: str) -> None:
    """``bench_env.json`` and ``bench_env.md`` in ``out_dir``, each written atomically."""
    with atomic_path(out_dir / "bench_env.json", suffix=".json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    with atomic_path(out_dir / "bench_env.md", suffix=".md") as tmp:
        tmp.write_text(markdown)
    print(f"wrote {out_dir / 'bench_env.json'} and {out_dir / 'bench_env.md'}")


if __name__ == "__main__":
    main()
