"""Speed of the envs: simulated seconds per wall second, side by side in one run.

    python benchmarks/bench_env.py [--steps 400] [--repeats 3] [--terrain flat mixed]
                                   [--baseline SRC]

(a) one env in this process: ``QuadImpact-v0`` per terrain for channel = "estimated",
    "true" and "none", and ``QuadImpactEvents-v0`` (the study's env) for the channels
    "estimated" and "blind": env steps per second and the real-time factor (simulated s per
    wall s), with the estimator's share of step time, timed inside the env (its
    ``ImpactEstimator.run`` calls; the estimator runs in every mode, for ``info``);
(b) two SB3 ``SubprocVecEnv`` workers (v0, "estimated", the last terrain), total
    throughput;
(c) two independent processes, one env each, stepping side by side (how a study's runs
    share the machine), total throughput;
(d) with ``--baseline SRC`` (a checkout of another version, e.g. ``git worktree add
    /tmp/old REV``): rows (a) of the mixed course timed with that version's code in a child
    process, in this run, and the ratio now / then.

Every env runs a 50 m course, so that no episode ends at the finish line; each figure is the
median over ``--repeats`` runs of ``--steps`` steps after a warm-up, zero actions (or, with
``--actions random``, uniform random ones in (a) and (d); (b) and (c) stay at zero) (episodes
that end are reset, reset time not counted in (a) and (d), counted in (b) and (c)).
Target (issue 13): >= 25x real time with the estimator on, mixed course, zero action;
the estimator <= 25 % of step time. Writes ``results/bench_env.{json,md}`` (``--out-dir``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from estimator.fileio import atomic_path

TARGET_REALTIME = 25.0
TARGET_ESTIMATOR_SHARE = 0.25
V0, EVENTS = "QuadImpact-v0", "QuadImpactEvents-v0"


def make_env(env_id: str, terrain: str, channel: str):
    """The env with a 50 m course; ``channel``: v0's impact channel or the event env's arm."""
    if env_id == EVENTS:
        from quadenv.event_env import QuadImpactEventEnv

        return QuadImpactEventEnv(terrain=terrain, channel=channel, course_length=50.0)
    from quadenv.env import QuadImpactEnv

    return QuadImpactEnv(terrain=terrain, channel=channel, course_length=50.0)


def time_single(env_id: str, channel: str, terrain: str, steps: int, seed: int,
                actions: str = "zero") -> tuple[float, float]:
    """(wall seconds per step, seconds per step inside the estimator); ``actions`` "zero"
    or "random" (uniform in the box, a new one every step, seeded)."""
    env = make_env(env_id, terrain, channel)
    spent = [0.0]
    run = env._estimator.run

    def timed_run(*args):
        start = time.perf_counter()
        out = run(*args)
        spent[0] += time.perf_counter() - start
        return out

    env._estimator.run = timed_run
    env.reset(seed=seed)
    rng, shape = np.random.default_rng(seed), env.action_space.shape

    def action() -> np.ndarray:
        return rng.uniform(-1.0, 1.0, shape) if actions == "random" else np.zeros(shape)

    for _ in range(20):  # warm-up (compiled kernels, caches)
        env.step(action())
    spent[0], total = 0.0, 0.0
    for _ in range(steps):
        next_action = action()
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(next_action)
        total += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    env.close()
    return total / steps, spent[0] / steps


def time_subproc(n_envs: int, terrain: str, steps: int, seed: int) -> float:
    """Wall seconds per vectorised step of ``n_envs`` SubprocVecEnv workers."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(f"quadenv:{V0}", n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv,
                        env_kwargs={"terrain": terrain, "course_length": 50.0})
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
    env = make_env(V0, terrain, "estimated")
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
    from agents.rollout import SPAWN

    barrier, results = SPAWN.Barrier(n_procs), SPAWN.Queue()
    procs = [SPAWN.Process(target=_independent_worker,
                         args=(terrain, steps, seed + i, barrier, results))
             for i in range(n_procs)]
    for proc in procs:
        proc.start()
    rates = [results.get(timeout=600) for _ in procs]
    for proc in procs:
        proc.join()
    return float(sum(rates))


def time_baseline(src: Path, cases: list[tuple[str, str]], steps: int, repeats: int,
                  actions: str = "zero") -> dict[str, float]:
    """Median wall seconds per step of (env_id, channel) on the mixed course with the code
    in ``src``, timed in a child process (``--single``) that imports it first."""
    out = {}
    for env_id, channel in cases:
        command = [sys.executable, str(Path(__file__).resolve()), "--single", env_id, channel,
                   "--steps", str(steps), "--repeats", str(repeats), "--actions", actions]
        child_env = {**os.environ, "PYTHONPATH": str(Path(src).resolve())}
        done = subprocess.run(command, env=child_env, capture_output=True, text=True,
                              check=False)
        if done.returncode != 0:
            out[f"{env_id}/{channel}"] = float("nan")
            print(f"baseline {env_id}/{channel} failed in {src}:\n{done.stderr[-2000:]}")
            continue
        out[f"{env_id}/{channel}"] = float(done.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--terrain", nargs="+", default=["flat", "mixed"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline", type=Path, default=None, metavar="SRC",
                        help="a source tree of another version to time beside this one")
    parser.add_argument("--actions", choices=("zero", "random"), default="zero",
                        help="the timed steps' actions (a): zero, or uniform in the box")
    parser.add_argument("--single", nargs=2, metavar=("ENV_ID", "CHANNEL"), default=None,
                        help=argparse.SUPPRESS)  # the baseline's child process
    parser.add_argument("--out-dir", type=Path, default=Path("results"),
                        help="where bench_env.json and bench_env.md go")
    args = parser.parse_args(argv)
    if args.steps < 10 or args.repeats < 1 or args.workers < 1:
        parser.error("need --steps >= 10, --repeats >= 1, --workers >= 1")
    if args.single:
        print(statistics.median(time_single(*args.single, "mixed", args.steps, seed,
                                            args.actions)[0]
                                for seed in range(args.repeats)))
        return
    step_time = make_env(V0, "flat", "none").dt
    machine = (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
               f"{args.steps} steps x {args.repeats} repeats, {step_time * 1e3:.0f} ms simulated "
               f"per step, 50 m courses, {args.actions} actions in the single-env rows")
    print(machine)
    cases = [(V0, terrain, mode) for terrain in args.terrain
             for mode in ("estimated", "true", "none")]
    cases += [(EVENTS, "mixed", channel) for channel in ("estimated", "blind")]
    rows = {}
    for env_id, terrain, channel in cases:
        runs = [time_single(env_id, channel, terrain, args.steps, seed, args.actions)
                for seed in range(args.repeats)]
        rows[env_id, terrain, channel] = (statistics.median(r[0] for r in runs),
                                          statistics.median(r[1] for r in runs))
    baseline = (time_baseline(args.baseline, [(V0, "estimated"), (EVENTS, "estimated")],
                              args.steps, args.repeats, args.actions)
                if args.baseline else {})
    table = ["| env | terrain | impact channel | env steps/s | real-time factor | "
             "estimator share of step |", "|---|---|---|---|---|---|"]
    records = []
    for (env_id, terrain, channel), (wall, est) in rows.items():
        table.append(f"| {env_id} | {terrain} | {channel} | {1 / wall:.0f} | "
                     f"{step_time / wall:.1f}x | {est / wall:.1%} |")
        records.append({"env": env_id, "terrain": terrain, "channel": channel,
                        "steps_per_s": 1 / wall, "realtime_factor": step_time / wall,
                        "estimator_share": est / wall})
    print("\n" + "\n".join(table))
    verdicts = []
    for env_id, terrain in [(V0, t) for t in args.terrain] + [(EVENTS, "mixed")]:
        wall_est, est = rows[env_id, terrain, "estimated"]
        realtime, share = step_time / wall_est, est / wall_est
        verdicts.append(
            f"{env_id} {terrain}: real time {realtime:.1f}x (>= {TARGET_REALTIME:g}x) "
            f"{'met' if realtime >= TARGET_REALTIME else 'MISSED'}, estimator share {share:.1%} "
            f"(<= {TARGET_ESTIMATOR_SHARE:.0%}) "
            f"{'met' if share <= TARGET_ESTIMATOR_SHARE else 'MISSED'}")
    comparison = []
    for key, then in baseline.items():
        env_id, channel = key.split("/")
        now = rows[env_id, "mixed", channel][0]
        comparison.append(f"| {env_id} | mixed | {channel} | {step_time / then:.1f}x | "
                          f"{step_time / now:.1f}x | {then / now:.2f}x |")
    terrain = args.terrain[-1]
    single = rows[V0, terrain, "estimated"][0]
    vec = statistics.median(time_subproc(args.workers, terrain, args.steps, seed)
                            for seed in range(args.repeats))
    total = args.workers / vec
    workers = (f"{args.workers} SubprocVecEnv workers ({V0}, {terrain}, estimated): "
               f"{total:.0f} env steps/s in all, {total * step_time:.1f}x real time in all; "
               f"{total * single:.2f}x one in-process env")
    independent = statistics.median(time_independent(args.workers, terrain, args.steps, seed)
                                    for seed in range(args.repeats))
    workers += (f"\n{args.workers} independent processes, one env each ({terrain}, "
                f"estimated), side by side: {independent:.0f} env steps/s in all, "
                f"{independent * single:.2f}x one in-process env")
    print(f"\n{workers}")
    markdown = [f"# bench_env\n\n`python benchmarks/bench_env.py"
                f"{' --baseline SRC' if args.baseline else ''}"
                f"{' --actions random' if args.actions == 'random' else ''}`; {machine}\n",
                *table, "",
                workers, ""]
    if comparison:
        markdown += ["Against the baseline source tree, timed in this run (real-time factor):",
                     "", "| env | terrain | channel | baseline | now | now / baseline |",
                     "|---|---|---|---|---|---|", *comparison, ""]
        print("\n" + "\n".join(markdown[-len(comparison) - 2:]))
    markdown += ["targets:", *[f"- {v}" for v in verdicts]]
    print("\ntargets:\n  " + "\n  ".join(verdicts))
    summary = {"machine": machine, "steps": args.steps, "repeats": args.repeats,
               "step_time_s": step_time, "rows": records, "workers": args.workers,
               "workers_terrain": terrain, "workers_steps_per_s": total,
               "independent_steps_per_s": independent,
               "baseline_seconds_per_step": baseline, "verdicts": verdicts}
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
