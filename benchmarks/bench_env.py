"""Speed of the envs: simulated seconds per wall second, side by side in one run.

    python benchmarks/bench_env.py [--steps 400] [--repeats 3] [--terrain flat mixed]
                                   [--baseline REV_OR_SRC]

(a) one env in this process: ``QuadImpact-v0`` per terrain for channel = "estimated",
    "true" and "none", and ``QuadImpactEvents-v0`` (the study's env) for the channels
    "estimated" and "blind": env steps per second and the real-time factor (simulated s per
    wall s), with the estimator's share of step time, timed inside the env (its
    ``ImpactEstimator.run`` calls; the estimator runs in every mode, for ``info``);
(b) two SB3 ``SubprocVecEnv`` workers (v0, "estimated", the last terrain), total
    throughput;
(c) two independent processes, one env each, stepping side by side (how a study's runs
    share the machine), total throughput;
(d) with ``--baseline REV`` (a git revision, checked out in a detached worktree for the run,
    ``worktrees.detached``; or ``SRC``, a checkout's folder): ``QuadImpact-v0`` and
    ``QuadImpactEvents-v0`` on the mixed course with their default arm, zero and uniform
    random actions, with today's code and with the baseline's, and pybullet's own
    ``MinitaurBulletEnv`` (``minitaur_yardstick``) as a yardstick, each in a child process
    (``env_child.py``, cwd and ``PYTHONPATH`` at its tree), interleaved (current, baseline,
    Minitaur, ... ``--repeats`` rounds): the real-time factor of each (the env's own
    simulated s per step, ``env.unwrapped.dt``; Minitaur's ``_time_step * _action_repeat``,
    over the wall s per step), now / baseline and now / Minitaur. Targets: each env
    >= 2x the baseline and >= 6x Minitaur.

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
import time
from pathlib import Path

import numpy as np
from env_child import ACTIONS, case_name
from worktrees import REPO, detached, import_this_tree, is_revision, run_child, short_revision

import_this_tree()  # before the project's own imports

from estimator.fileio import atomic_path  # noqa: E402

TARGET_REALTIME = 25.0
TARGET_ESTIMATOR_SHARE = 0.25
TARGET_VS_BASELINE = 2.0
TARGET_VS_MINITAUR = 6.0
CHILD = Path(__file__).resolve().parent / "env_child.py"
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
    # The estimator: ``estimator`` since the estimator protocol, ``_estimator`` before (a
    # baseline tree's env).
    holder = env.estimator if hasattr(env, "estimator") else env._estimator
    run = holder.run

    def timed_run(*args):
        start = time.perf_counter()
        out = run(*args)
        spent[0] += time.perf_counter() - start
        return out

    holder.run = timed_run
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


def compare(baseline: Path, steps: int, repeats: int) -> dict[str, list[dict]]:
    """``{"current" | "baseline" | "minitaur": [child results]}``, ``repeats`` rounds of
    current, baseline, Minitaur (seeds 0, 1, ...)."""
    variants = {"current": (REPO, []), "baseline": (Path(baseline), []),
                "minitaur": (REPO, ["--minitaur"])}
    runs: dict[str, list[dict]] = {name: [] for name in variants}
    for seed in range(repeats):
        for name, (tree, extra) in variants.items():
            run = run_child(CHILD, tree, [*extra, "--steps", str(steps), "--seed", str(seed)])
            runs[name].append(run)
            rates = ", ".join(f"{k} {v['sim_dt_s'] / v['s_per_step']:.1f}x"
                              for k, v in run.items() if k != "load_1min")
            print(f"{name:>8} (load {run['load_1min']:.1f}): {rates}", flush=True)
    return runs


def realtime_factors(runs: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    """``{variant: {case: real-time factor}}``: the env's simulated s per step over the
    median wall s per step."""
    out: dict[str, dict[str, float]] = {}
    for name, rows in runs.items():
        cases = [k for k in rows[0] if k != "load_1min"]
        out[name] = {case: rows[0][case]["sim_dt_s"]
                     / statistics.median(r[case]["s_per_step"] for r in rows)
                     for case in cases}
    return out


def comparison_rows(factors: dict[str, dict[str, float]]) -> tuple[list[str], list[dict]]:
    """The comparison table's markdown rows and records, and each env's verdicts."""
    lines = ["| env | actions | baseline | now | now / baseline | Minitaur | now / Minitaur |"
             " targets (>= 2x baseline, >= 6x Minitaur) |", "|---|---|---|---|---|---|---|---|"]
    records = []
    for case, now in factors["current"].items():
        env_id, actions = case.split("/")
        then = factors["baseline"].get(case, float("nan"))
        minitaur = factors["minitaur"][case_name("Minitaur", actions)]
        vs_base, vs_minitaur = now / then, now / minitaur
        met = vs_base >= TARGET_VS_BASELINE and vs_minitaur >= TARGET_VS_MINITAUR
        lines.append(f"| {env_id} | {actions} | {then:.1f}x | {now:.1f}x | {vs_base:.2f} | "
                     f"{minitaur:.2f}x | {vs_minitaur:.1f} | "
                     f"{'met' if met else 'MISSED'} |")
        records.append({"env": env_id, "actions": actions, "baseline_realtime": then,
                        "realtime": now, "minitaur_realtime": minitaur,
                        "now_vs_baseline": vs_base, "now_vs_minitaur": vs_minitaur,
                        "met": met})
    return lines, records


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--terrain", nargs="+", default=["flat", "mixed"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline", default=None, metavar="REV_OR_SRC",
                        help="a git revision (e.g. d3d59ad) or a checkout's folder of another "
                             "version to time beside this one, with Minitaur (d)")
    parser.add_argument("--actions", choices=ACTIONS, default="zero",
                        help="the timed steps' actions (a): zero, or uniform in the box")
    parser.add_argument("--out-dir", type=Path, default=Path("results"),
                        help="where bench_env.json and bench_env.md go")
    args = parser.parse_args(argv)
    if args.steps < 10 or args.repeats < 1 or args.workers < 1:
        parser.error("need --steps >= 10, --repeats >= 1, --workers >= 1")
    if args.baseline is not None and not Path(args.baseline).is_dir() \
            and not is_revision(args.baseline):
        parser.error(f"--baseline {args.baseline!r} is neither a folder nor a git revision")
    return args


def baseline_comparison(args) -> tuple[list[str], dict]:
    """(d): markdown lines and the JSON record; the baseline checked out if a revision."""
    source = args.baseline
    if Path(source).is_dir():
        runs = compare(Path(source), args.steps, args.repeats)
        label = f"the source tree {Path(source).name}"
    else:
        with detached({"baseline": source}, prefix="bench-env-") as trees:
            runs = compare(trees["baseline"], args.steps, args.repeats)
        label = f"{short_revision(source)} (a detached worktree)"
    factors = realtime_factors(runs)
    table, records = comparison_rows(factors)
    command = (f"python benchmarks/bench_env.py --baseline {source} --steps {args.steps} "
               f"--repeats {args.repeats}")
    loads = [r["load_1min"] for rows in runs.values() for r in rows]
    lines = ["## (d) Today's code against a baseline, and pybullet's Minitaur", "",
             f"`{command}`: current = {short_revision('HEAD')} (this checkout), baseline = "
             f"{label}; mixed course, default arm; {args.repeats} rounds of current, "
             "baseline, Minitaur in child processes, interleaved; real-time factor = the "
             "env's simulated s per step (its dt: "
             + ", ".join(f"{case} {1e3 * v['sim_dt_s']:.0f} ms"
                         for case, v in runs["current"][0].items() if "/zero" in case)
             + f"; Minitaur {1e3 * runs['minitaur'][0]['Minitaur/zero']['sim_dt_s']:.0f} ms) "
             f"over the median wall s per step; 1-minute load before the children "
             f"{min(loads):.1f}-{max(loads):.1f}.", "", *table, ""]
    return lines, {"command": command, "runs": runs, "realtime_factors": factors,
                   "rows": records, "targets": {"vs_baseline": TARGET_VS_BASELINE,
                                                "vs_minitaur": TARGET_VS_MINITAUR}}


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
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
    comparison, baseline = baseline_comparison(args) if args.baseline else ([], None)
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
                f"{' --baseline ' + args.baseline if args.baseline else ''}"
                f"{' --actions random' if args.actions == 'random' else ''}`; {machine}\n",
                *table, "",
                workers, ""]
    if comparison:
        markdown += comparison
        print("\n" + "\n".join(comparison))
    markdown += ["targets:", *[f"- {v}" for v in verdicts]]
    print("\ntargets:\n  " + "\n  ".join(verdicts))
    summary = {"machine": machine, "steps": args.steps, "repeats": args.repeats,
               "step_time_s": step_time, "rows": records, "workers": args.workers,
               "workers_terrain": terrain, "workers_steps_per_s": total,
               "independent_steps_per_s": independent,
               "baseline": baseline, "verdicts": verdicts}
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
