"""Issue 14's algorithm pilots: does RecurrentPPO or TQC replace PPO?

    python -m studies.pilots [--runs runs/pilots] [--ppo runs/study/estimated-s0]
                            [--timesteps 300000] [--episodes 100] [--algos ...]
                            [--out results/pilots]

The pilot runs are the study's estimated arm, seed 0, with another algorithm (sb3-contrib's;
their settings are ``agents.config.ALGO_DEFAULTS``)::

    python -m studies.arms --algo recurrent_ppo --arms estimated --seeds 1 \\
        --timesteps 300000 --eval-freq 50000 --checkpoint-freq 50000 --terrains mixed \\
        --runs runs/pilots --out results/pilots/recurrent_ppo

and the same with ``--algo tqc``. PPO's pilot is the study's own run of that arm and seed.

The rule (fixed before any pilot had finished): each algorithm's policy at the same env-step
budget (``--timesteps``: its checkpoint there, or its final policy if it stopped there)
walks the same ``--episodes`` validation courses of the training env (the mixed course,
seeds ``VALIDATION_SEED_BASE + i``; never a test course). Another algorithm replaces PPO
only if its success beats PPO's with the paired bootstrap interval of the difference above
zero; otherwise PPO, the default, stays. One seed each: a pilot, not a study.

Writes ``OUT/results.json``, ``OUT/results.md`` and ``OUT/curves.png`` (the validation
learning curves up to the budget).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from estimator.fileio import save_figure, write_results
from studies.common import (
    SPAWN,
    VALIDATION_SEED_BASE,
    median_rate,
    outcome_rows,
    training_segments,
)
from studies.stats import bootstrap_interval

PILOT_ALGOS = ("recurrent_ppo", "tqc")


def pilot_runs(runs_dir: Path, ppo_run: Path, algos: tuple[str, ...] = PILOT_ALGOS
               ) -> dict[str, Path]:
    """The run folder of each algorithm: PPO's study run and those of ``algos`` that
    exist."""
    runs = {"ppo": Path(ppo_run)}
    for algo in algos:
        run = Path(runs_dir) / f"{algo}-estimated-s0"
        if run.is_dir():
            runs[algo] = run
    return runs


def policy_at(run: Path, timesteps: int) -> str | int:
    """``SavedPolicy``'s ``which`` for ``run``'s policy after ``timesteps`` env steps."""
    from agents.factory import checkpoint_files  # (deferred: SB3 and torch)

    if checkpoint_files(run, timesteps)[0].is_file():
        return timesteps
    summary = run / "summary.json"
    if summary.is_file() and json.loads(summary.read_text())["timesteps"] == timesteps:
        return "final"
    raise FileNotFoundError(f"{run} has no policy at {timesteps} env steps (no checkpoint "
                            "there, and it did not end there): train it on, or lower "
                            "--timesteps")


def score(run: str, timesteps: int | str, episodes: int) -> list[dict]:
    """``run``'s policy at ``timesteps`` env steps (or "final": its final policy) on
    ``episodes`` validation courses (plain data, so it can run in a process pool)."""
    import torch  # (deferred, with SB3: the driver process needs neither)

    from agents.evaluate import run_episodes
    from agents.policy import SavedPolicy

    torch.set_num_threads(1)
    which = "final" if timesteps == "final" else policy_at(Path(run), timesteps)
    saved = SavedPolicy(Path(run), which)
    env = saved.make_env()
    stats = run_episodes(env, saved.bind(env), episodes, VALIDATION_SEED_BASE)
    env.close()
    return outcome_rows(stats)


def training_rate(run: Path, timesteps: int) -> float | None:
    """The run's training env steps/s up to ``timesteps``: the median over its training
    processes of ``studies.common.training_segments``' rollout rate (None unlogged)."""
    return median_rate(training_segments(run), up_to_step=timesteps)


def choose(successes: dict[str, np.ndarray]) -> tuple[str, dict[str, tuple]]:
    """The rule: (the algorithm to keep, each pilot's paired success difference against
    PPO as (mean, low, high)). ``successes``: per algorithm, 0/1 per validation course,
    the same courses in the same order; "ppo" among them."""
    if "ppo" not in successes:
        raise ValueError("the pilots are judged against PPO: give its run")
    lengths = {len(v) for v in successes.values()}
    if len(lengths) != 1:
        raise ValueError(f"every algorithm needs the same courses; got {lengths} courses")
    differences = {algo: bootstrap_interval(values, paired_with=successes["ppo"])
                   for algo, values in successes.items() if algo != "ppo"}
    winners = [algo for algo, (mean, low, _) in differences.items() if mean > 0 and low > 0]
    best = max(winners, key=lambda algo: differences[algo][0], default="ppo")
    return best, differences


def learning_curve(run: Path, timesteps: int) -> list[dict]:
    """The run's validation evaluations up to ``timesteps`` (+1: an evaluation lands on the
    step after its boundary)."""
    curve = json.loads((run / "evaluations.json").read_text())
    return [p for p in curve if p["timesteps"] <= timesteps + 1]


def plot_curves(curves: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for algo, curve in curves.items():
        ax.plot([p["timesteps"] for p in curve], [p["success_rate"] for p in curve],
                marker="o", label=algo)
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation success (10 courses)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend()
    ax.set_title("Pilots: the estimated arm, seed 0, mixed course")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def markdown(report: dict) -> str:
    lines = [f"# Algorithm pilots: {report['episodes']} validation courses at "
             f"{report['timesteps']:,} env steps", "",
             "| algorithm | success [95 %] | falls | distance (m) | minus PPO, success "
             "(paired 95 %) | training steps/s |", "|---|---|---|---|---|---|"]
    for algo, entry in report["algorithms"].items():
        s = entry["success"]
        diff = entry.get("success_minus_ppo")
        diff_text = "" if diff is None else f"{diff[0]:+.2f} [{diff[1]:+.2f}, {diff[2]:+.2f}]"
        rate = entry["training_steps_per_s"]
        lines.append(f"| {algo} | {s[0]:.2f} [{s[1]:.2f}, {s[2]:.2f}] | "
                     f"{entry['fall'][0]:.2f} | {entry['distance'][0]:.2f} | {diff_text} | "
                     f"{'n/a' if rate is None else f'{rate:.0f}'} |")
    lines += ["", f"**Kept: {report['kept']}.** {report['rule']}", "",
              "Training steps/s: the median rate from one logged rollout to the next of the "
              "run's training processes up to the budget (its TensorBoard events), while "
              "another run shared the 2 cores: a rough figure (`benchmarks/bench_algos.py` "
              "measures them one after the other).", "", "![validation curves](curves.png)", ""]
    return "\n".join(lines)


def run_pilots(runs: dict[str, Path], timesteps: int, episodes: int, out: Path,
               workers: int = 2) -> dict:
    for run in runs.values():
        policy_at(run, timesteps)  # fail before scoring anything
    with ProcessPoolExecutor(workers, mp_context=SPAWN) as pool:
        futures = {algo: pool.submit(score, str(run), timesteps, episodes)
                   for algo, run in runs.items()}
        rows = {algo: f.result() for algo, f in futures.items()}
    successes = {algo: np.array([r["success"] for r in rs]) for algo, rs in rows.items()}
    kept, differences = choose(successes)
    algorithms = {}
    for algo, rs in rows.items():
        algorithms[algo] = {
            "run": runs[algo].name,
            **{m: bootstrap_interval(np.array([r[m] for r in rs]))
               for m in ("success", "fall", "distance")},
            "success_minus_ppo": differences.get(algo),
            "training_steps_per_s": training_rate(runs[algo], timesteps),
            "rows": rs}
    report = {"timesteps": timesteps, "episodes": episodes, "first_seed": VALIDATION_SEED_BASE,
              "kept": kept, "rule": "A pilot replaces PPO only if its validation success "
              "beats PPO's with the paired 95 % interval of the difference above zero.",
              "algorithms": algorithms}
    out.mkdir(parents=True, exist_ok=True)
    plot_curves({algo: learning_curve(run, timesteps) for algo, run in runs.items()},
                out / "curves.png")
    write_results(out, report, markdown(report), indent=2)
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, default=Path("runs/pilots"),
                        help="the pilots' --runs folder")
    parser.add_argument("--ppo", type=Path, default=Path("runs/study/estimated-s0"),
                        help="PPO's run (the study's estimated arm, seed 0)")
    parser.add_argument("--timesteps", type=int, default=300_000, help="the budget compared")
    parser.add_argument("--episodes", type=int, default=100, help="validation courses")
    parser.add_argument("--algos", nargs="+", choices=PILOT_ALGOS, default=list(PILOT_ALGOS),
                        help="the pilots judged against PPO (those with a run)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/pilots"))
    args = parser.parse_args(argv)
    if min(args.timesteps, args.episodes, args.workers) < 1:
        parser.error("--timesteps, --episodes and --workers must be positive")
    runs = pilot_runs(args.runs, args.ppo, tuple(args.algos))
    if len(runs) == 1:
        parser.error(f"no pilot run in {args.runs}: train them first (the commands are "
                     "in python -m studies.pilots --help)")
    report = run_pilots(runs, args.timesteps, args.episodes, args.out, args.workers)
    print(markdown(report))


if __name__ == "__main__":
    main()
