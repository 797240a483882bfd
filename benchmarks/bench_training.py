"""Training throughput on this machine: PPO env steps per second, today's tree against a
baseline revision, and in each worker layout.

    python benchmarks/bench_training.py --baseline REV [--pairs 3] [--rollouts 2]
                                        [--n-steps N] [--also-vec-env dummy]
    python benchmarks/bench_training.py [--layouts] [--env QuadImpact-v0] [--rollouts 3]

``--baseline REV`` (e.g. d3d59ad): the main job (``train_rl.py`` with no options: its env,
arm, curriculum, base action, n_envs, vec_env and PPO hyperparameters, each tree's own
``TrainConfig`` / ``train_cli`` defaults) with today's code (this checkout) and with a
detached worktree of REV (``worktrees.detached``), each run in a child process
(``train_child.py``, cwd and ``PYTHONPATH`` at the tree, this interpreter): one warm-up
rollout + update, then ``--rollouts`` timed rollouts + updates. The runs interleave (current,
baseline, current, ...; ``--pairs`` of each) so the machine's load hits both alike; prints
each run, the medians and the ratio now / baseline (env steps/s and simulated s per wall s,
from each env's ``dt``). ``--n-steps`` shortens both trees' rollouts alike;
``--also-vec-env`` adds today's tree with another vec env to the rotation (the layout choice).

``--layouts`` (and the default without ``--baseline``): the layouts table, measured one
after the other in this process's tree (the same env, PPO settings and ``--rollouts``
rollouts + updates each, after one warm-up rollout):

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
``results/bench_training.{json,md}`` with the sections run. Targets (issue 13): >= 1000 env
steps/s in all on 2 cores as the study runs; >= 700 for one training run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

from worktrees import REPO, detached, import_this_tree, run_child, short_revision

import_this_tree()  # before the project's own imports

from agents.rollout import SPAWN  # noqa: E402
from estimator.fileio import atomic_path  # noqa: E402

CHILD = Path(__file__).resolve().parent / "train_child.py"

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


def rotation(pairs: int, variants: list[str]) -> list[str]:
    """The run order: ``variants`` in turn (current, baseline, ...), ``pairs`` rounds."""
    return [name for _ in range(pairs) for name in variants]


def compare(trees: dict[str, tuple[Path, list[str]]], pairs: int, common: list[str]
            ) -> dict[str, list[dict]]:
    """``{variant: [runs]}``: each variant (a tree and its extra child options) ``pairs``
    times, interleaved."""
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for name in rotation(pairs, list(trees)):
        tree, extra = trees[name]
        run = run_child(CHILD, tree, [*common, *extra])
        runs[name].append(run)
        print(f"{name:>22}: {run['steps_per_s']:6.0f} env steps/s in all, "
              f"{run['collect_steps_per_s']:6.0f} collecting, "
              f"{run['steps_per_s'] * run['sim_dt_s']:5.1f}x real time, "
              f"{run['cpu_ms_per_step']:.2f} CPU ms per step "
              f"(load {run['load_1min']:.1f})", flush=True)
    return runs


def summarise_comparison(runs: dict[str, list[dict]]) -> dict:
    """Medians per variant and each one's ratio to the baseline (env steps/s, and simulated
    s per wall s)."""
    out = {}
    for name, rows in runs.items():
        out[name] = {key: statistics.median(r[key] for r in rows)
                     for key in ("steps_per_s", "collect_steps_per_s", "cpu_ms_per_step")}
        out[name]["realtime_factor"] = statistics.median(r["steps_per_s"] * r["sim_dt_s"]
                                                         for r in rows)
        out[name]["sim_dt_s"] = rows[0]["sim_dt_s"]
        out[name]["settings"] = rows[0]["settings"]
    base = out["baseline"]
    for row in out.values():
        row["vs_baseline"] = row["steps_per_s"] / base["steps_per_s"]
        row["realtime_vs_baseline"] = row["realtime_factor"] / base["realtime_factor"]
        row["cpu_vs_baseline"] = row["cpu_ms_per_step"] / base["cpu_ms_per_step"]
    return out


def comparison_markdown(command: str, head: str, baseline: str, runs: dict[str, list[dict]],
                        summary: dict) -> list[str]:
    lines = ["## The main job, today's tree against a baseline, one sitting", "",
             f"`{command}` (current = {head}, baseline = {baseline}; runs interleaved; each: "
             "a warm-up rollout + update, then the timed rollouts + updates; no evaluation)",
             "", "| variant | env steps/s in all | collecting only | sim s per wall s | "
             "now / baseline | CPU ms per env step (all processes) | CPU now / baseline | "
             "settings |", "|---|---|---|---|---|---|---|---|"]
    for name, row in summary.items():
        s = row["settings"]
        lines.append(
            f"| {name} | {row['steps_per_s']:.0f} | {row['collect_steps_per_s']:.0f} | "
            f"{row['realtime_factor']:.1f}x | {row['vs_baseline']:.2f}x | "
            f"{row['cpu_ms_per_step']:.2f} | {row['cpu_vs_baseline']:.2f} | {s['env_id']}, "
            f"{s['arm']}, {s['n_envs']} envs {s['vec_env']}, n_steps {s['n_steps']}, "
            f"batch {s['batch_size']}, {s['n_epochs']} epochs, "
            f"{row['sim_dt_s'] * 1e3:.0f} ms per step |")
    lines += ["", "Each run (in order):", "",
              "| variant | env steps/s | CPU ms per env step | load (1 min) before |",
              "|---|---|---|---|"]
    order = {name: iter(rows) for name, rows in runs.items()}
    for name in rotation(len(next(iter(runs.values()))), list(runs)):
        run = next(order[name])
        lines.append(f"| {name} | {run['steps_per_s']:.0f} | {run['cpu_ms_per_step']:.2f} | "
                     f"{run['load_1min']:.1f} |")
    return lines + [""]


def layouts(args) -> tuple[list[str], dict]:
    """The layouts table (a)-(f) of today's tree (in this process)."""
    start = time.perf_counter()
    rollouts = args.rollouts or 3
    common = (args.n_steps or 1024, args.batch_size, rollouts)
    rows = {
        "(a) one run, one env in-process": measure(args.env, 1, *common),
        "(b) one run, 2 SubprocVecEnv workers": measure(args.env, 2, *common),
        "(c) 2 independent runs side by side": measure_side_by_side(2, args.env, *common),
        "(d) one run, 4 envs in-process (DummyVecEnv)": measure(
            args.env, 4, *common, vec_env="dummy"),
        "(e) 2 independent runs side by side, 4 in-process envs each": measure_side_by_side(
            2, args.env, *common, envs_per_run=4),
    }
    batch_rows = {size: measure(args.env, 1, common[0], size, rollouts)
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
    lines = [
        "## Layouts", "",
        f"`python benchmarks/bench_training.py --layouts --env {args.env} --rollouts "
        f"{rollouts} --n-steps {common[0]}`; PPO (the project's defaults, n_steps "
        f"{common[0]} per env, batch {args.batch_size}), torch 1 thread per process; "
        f"{rollouts} rollouts + updates per layout after a warm-up; no evaluation. "
        f"Wall time: {time.perf_counter() - start:.0f} s.", "",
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
    lines += ["", "targets:", *(f"- {k}: {v}" for k, v in verdicts.items()), ""]
    return lines, {"env": args.env, "layouts": rows,
                   "batch_sizes": {str(k): v for k, v in batch_rows.items()},
                   "verdicts": verdicts}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", metavar="REV", default=None,
                        help="a git revision to time the main job against, e.g. d3d59ad")
    parser.add_argument("--pairs", type=int, default=3,
                        help="timed runs of each variant (interleaved)")
    parser.add_argument("--also-vec-env", choices=("subproc", "dummy"), nargs="*", default=[],
                        help="today's tree with this vec env too, in the same rotation")
    parser.add_argument("--layouts", action="store_true",
                        help="also the layouts table (the default without --baseline)")
    parser.add_argument("--env", default="QuadImpact-v0", help="the layouts table's env")
    parser.add_argument("--rollouts", type=int, default=None,
                        help="timed rollouts + updates per run (None: 2 per main-job run, "
                             "3 per layout)")
    parser.add_argument("--n-steps", type=int, default=None,
                        help="PPO n_steps per env (None: the main job's, 2048; the layouts "
                             "table's: 1024)")
    parser.add_argument("--batch-size", type=int, default=256, help="the layouts table's")
    parser.add_argument("--batch-sizes", type=int, nargs="*", default=[64, 256, 1024])
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    given = [v for v in (args.rollouts, args.n_steps) if v is not None]
    if min([args.batch_size, args.pairs, *given]) < 1:
        parser.error("--rollouts, --n-steps, --pairs and --batch-size must be >= 1")
    args.layouts = args.layouts or args.baseline is None
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    machine = f"{platform.machine()}, {os.cpu_count()} cores"
    lines = ["# bench_training", "", f"machine: {machine}", ""]
    payload: dict = {"machine": machine}
    if args.baseline is not None:
        head = short_revision("HEAD")
        common = ["--rollouts", str(args.rollouts or 2)]
        if args.n_steps is not None:
            common += ["--n-steps", str(args.n_steps)]
        command = (f"python benchmarks/bench_training.py --baseline {args.baseline} --pairs "
                   f"{args.pairs} " + " ".join(common)
                   + (f" --also-vec-env {' '.join(args.also_vec_env)}"
                      if args.also_vec_env else ""))
        with detached({"baseline": args.baseline}, prefix="bench-training-") as trees:
            variants = {"current": (REPO, []), "baseline": (trees["baseline"], [])}
            for vec_env in args.also_vec_env:
                variants[f"current, {vec_env}"] = (REPO, ["--vec-env", vec_env])
            runs = compare(variants, args.pairs, common)
        summary = summarise_comparison(runs)
        now = summary["current"]
        print(f"median current {now['steps_per_s']:.0f}, baseline "
              f"{summary['baseline']['steps_per_s']:.0f} env steps/s: now / baseline "
              f"{now['vs_baseline']:.2f} (sim s per wall s: {now['realtime_vs_baseline']:.2f}; "
              f"CPU per env step: {now['cpu_vs_baseline']:.2f})")
        lines += comparison_markdown(command, head, args.baseline, runs, summary)
        payload["main_job"] = {"command": command, "current": head,
                               "baseline": args.baseline, "runs": runs, "summary": summary}
    if args.layouts:
        text, rows = layouts(args)
        lines += text
        payload.update(rows)
    text = "\n".join(lines) + "\n"
    print(text)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out_dir / "bench_training.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=2))
    with atomic_path(args.out_dir / "bench_training.md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
