"""Does the sensor-free impact estimate help a policy? The arms study on the event env.

    python -m studies.arms [--seeds 5] [--timesteps 1000000] [--test-episodes 100]
                           [--arms blind currents estimated true] [--runs runs/study]
                           [--out results/study] [--workers 2] [--ray ADDRESS] [--report]
                           [--status] [--archive-now] [--archive-dir OUT/runs]
                           [--algo ppo|sac|recurrent_ppo|tqc] [--base-action nominal]

Trains PPO on ``QuadImpactEvents-v0`` (the mixed course, the adaptive curriculum) in each
arm (``channel``: blind, currents, estimated, true) with ``--seeds`` seeds and the same
budget, each policy a residual on the best blind constant of the mixed course (the env's
``base_action``; ``--base-action nominal``: on the nominal trot), then scores every run's
final policy on the same ``--test-episodes`` test courses per terrain (seeds
``TEST_SEED_BASE + i``), beside the zero action (the nominal gait) and the best blind
constant per terrain (``results/blind_baseline``). The estimated arm is also scored with
its channel shuffled across legs and time (``shuffle_channel``: for the gait's events and
the policy's features, the issue's ablation; and for the features alone, which leaves the
gait its channel and so asks whether the policy itself uses it) and with PyBullet's true
channel swapped in. ``studies.arms.report`` turns that into the table (intervals, Welch
tests, bootstrap), the learning curves and the primary test (``PRIMARY_HYPOTHESIS``,
declared before the runs).

Resumable run by run: a run with its ``summary.json`` is not trained again, a killed run
continues from its newest checkpoint (its envs then draw new courses), and each finished
test evaluation is kept in ``RUN/test/``. Runs go seed by seed (every arm's seed 0 first),
so a study stopped early is balanced across arms; ``--report`` writes the results of the
finished runs without training any. The run folders are not kept in git; the archive
(``OUT/runs``, ``studies.arms.archive``) is: each run is archived once scored,
``--archive-now`` archives every run's progress (commit it), and a runs folder without a
run is first restored from the archive, so a fresh clone resumes the study where it was.

Runs are independent tasks: local processes (``--workers`` at a time, one env each), or
Ray tasks on an existing cluster with ``--ray ADDRESS`` (``pip install quadimpact[ray]``).

``--ladder KIND``: the ladder design (``studies.arms.ladder_score``; issue 33), with its own
defaults, runs and report folders (``LADDER_DEFAULTS``) and preregistration
(``LADDER_PRIMARY_HYPOTHESIS``); ``--levels`` and ``--blind-picks`` are its options.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agents.config import ALGOS, TrainConfig, best_blind_constants, load_run_config
from estimator.fileio import atomic_path
from quadenv.ladder import LADDER_KINDS, check_level
from studies.arms.archive import (
    ARCHIVE_NAME,
    archive_baselines,
    archive_run,
    has_policy,
    restore_missing,
    run_segments,
    run_steps,
)
from studies.arms.design import (
    ABLATION_TERRAINS,
    ABLATIONS,
    ARMS,
    BASELINE_ENV_KWARGS,
    BLIND_BASELINE,
    LADDER_ARMS,
    LADDER_BLIND_PICKS,
    LADDER_DEFAULTS,
    STUDY_DEFAULTS,
    cache_file,
    cached_baseline,
    cached_score,
    finished_steps,
    ladder_configs,
    ladder_label,
    run_name,
    run_scored,
    save_baseline,
    score_path,
    study_configs,
    test_variants,
)
from studies.arms.figures import collision_strip
from studies.arms.ladder_report import write_ladder_report
from studies.arms.ladder_score import (
    check_ladder_design,
    existing_picks,
    finished_ladder_runs,
    ladder_baseline_tasks,
    ladder_result,
    variants_for,
)
from studies.arms.report import write_report
from studies.blind_baseline import run_course
from studies.common import (
    ROW_KEYS,
    TERRAIN_ENVS,
    TERRAINS,
    TEST_SEED_BASE,
    median_rate,
    outcome_rows,
    run_local,
    run_ray,
)


def train_or_resume(config: TrainConfig, run: Path, archive: Path | None = None) -> dict:
    """The run's summary: trained now, continued from its newest checkpoint (a killed run,
    or a finished one given more ``timesteps``), or as it was when it finished. With
    ``archive``, each checkpoint is archived as it is saved (``studies.arms.archive``), so
    a session cut short leaves its newest checkpoint in the archive's folder."""
    from agents.training import latest_checkpoint, train  # (deferred: SB3 and torch)

    if (run / "config.json").is_file():
        saved, _ = load_run_config(run)
        if dataclasses.replace(saved, timesteps=config.timesteps) != config:
            raise ValueError(f"{run} holds a run of another design ({saved}); this study's "
                             f"is {config}. Give the study another --runs folder")
    summary_path = run / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        if summary["timesteps"] >= config.timesteps:
            return summary
        summary_path.unlink()  # extended: no longer finished
    keep = None if archive is None else (lambda: archive_run(run, archive))
    if latest_checkpoint(run) is not None:
        return train(config, run, resume=True, on_checkpoint=keep)
    if run.exists():  # killed before its first checkpoint: nothing worth keeping
        shutil.rmtree(run)
    return train(config, run, on_checkpoint=keep)


def score_run(run: Path, variant: str, terrain: str, episodes: int) -> list[dict]:
    """The run's final policy on ``terrain``'s test courses (one variant), cached in
    ``RUN/test/VARIANT__TERRAIN.json`` (scored again if the run trained on since)."""
    from agents.evaluate import run_episodes  # (deferred: SB3 and torch)
    from agents.policy import SavedPolicy

    path = score_path(run, variant, terrain)
    timesteps = json.loads((run / "summary.json").read_text())["timesteps"]
    cached = cached_score(path, episodes, timesteps, variant)
    if cached is not None:
        return cached["rows"]
    start = time.perf_counter()
    saved = SavedPolicy(run, "final")
    overrides = ABLATIONS.get(variant, {})
    env = saved.make_env(TERRAIN_ENVS[terrain], **overrides)
    policy = saved.bind(env, other_arm="channel" in overrides)
    rows = outcome_rows(run_episodes(env, policy, episodes, TEST_SEED_BASE))
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"episodes": episodes, "timesteps": timesteps,
                                   "first_seed": TEST_SEED_BASE, "overrides": overrides,
                                   "seconds": time.perf_counter() - start, "rows": rows}))
    return rows


def run_task(config_dict: dict, run_dir: str, test_episodes: int, terrains: tuple[str, ...],
             ablation_terrains: tuple[str, ...], archive: str | None = None) -> dict:
    """Train one run (or resume it, or take it as finished) and score its final policy;
    with ``archive``, keep what the study needs of it there (``studies.arms.archive``).

    Takes and returns plain data, so it can run in a process pool or as a Ray task.
    """
    import torch  # (deferred: the driver process needs no torch)

    torch.set_num_threads(1)
    config = TrainConfig(**config_dict)
    run = Path(run_dir)
    summary = train_or_resume(config, run, None if archive is None else Path(archive))
    start = time.perf_counter()
    test: dict[str, dict[str, list]] = {}
    for variant, terrain in test_variants(config.channel, terrains, ablation_terrains):
        test.setdefault(variant, {})[terrain] = score_run(run, variant, terrain, test_episodes)
    if archive is not None:
        archive_run(run, Path(archive))
    curve = json.loads((run / "evaluations.json").read_text())
    return {"name": run_name(config), "run_dir": run_dir, "config": config_dict,
            "train": summary, "curve": curve, "test": test,
            "test_seconds_now": time.perf_counter() - start}


def baseline_task(name: str, candidate: list[float], terrain: str, episodes: int,
                  cache: str, course_length: float) -> dict:
    """A constant blind action on ``terrain``'s test courses (cached in ``cache``; a cache
    of other courses or candidate, or with rows missing any of ``ROW_KEYS``, is scored
    again)."""
    path = cache_file(cache, name, terrain)
    cached = cached_baseline(path, episodes, candidate, course_length)
    if cached is not None:
        return cached
    rows = [run_course(terrain, tuple(candidate), TEST_SEED_BASE + i, course_length)
            for i in range(episodes)]
    return save_baseline(path, {
        "name": name, "terrain": terrain, "candidate": candidate, "episodes": episodes,
        "course_length": course_length,
        "rows": [{key: r[key] for key in ROW_KEYS} for r in rows]})


def finished_runs(configs: list[TrainConfig], runs_dir: Path, test_episodes: int,
                  terrains: tuple[str, ...], ablation_terrains: tuple[str, ...]) -> list[dict]:
    """``run_task``'s results of the runs already trained and scored (none is trained or
    scored here)."""
    results = []
    for config in configs:
        run = Path(runs_dir) / run_name(config)
        if not run_scored(config, run, test_episodes,
                          test_variants(config.channel, terrains, ablation_terrains)):
            continue
        results.append(run_task(dataclasses.asdict(config), str(run), test_episodes,
                                terrains, ablation_terrains))
    return results


def train_and_score(tasks: list, baseline_tasks: list, baseline_paths: list[Path],
                    baseline_labels: list[str], finished: Callable[[], list[dict]],
                    report_only: bool, workers: int, ray_address: str | None,
                    runs_dir: Path, archive: Path | None) -> tuple[list[dict], list[dict]]:
    """(baselines, run results) of a study: every task run (``tasks``, the baselines'
    first) locally or on Ray, the baselines archived; or, ``report_only``, the runs
    already finished (``finished()``) and the baselines whose cache file
    (``baseline_paths``) exists, the others named on stderr (``baseline_labels``)."""
    if report_only:
        cached = [path.is_file() for path in baseline_paths]
        baselines = [fn(*args) for (fn, args), ok in zip(baseline_tasks, cached, strict=True)
                     if ok]
        unscored = [label for label, ok in zip(baseline_labels, cached, strict=True) if not ok]
        if unscored:  # the report leaves them out; the study's next run scores them
            print(f"not in the report, never scored: {', '.join(unscored)}", file=sys.stderr)
        return baselines, finished()
    outputs = (run_ray(baseline_tasks + tasks, ray_address) if ray_address
               else run_local(baseline_tasks + tasks, workers))
    if archive is not None:
        archive_baselines(runs_dir, archive)
    return outputs[:len(baseline_tasks)], outputs[len(baseline_tasks):]


def run_study(configs: list[TrainConfig], runs_dir: Path, out: Path, test_episodes: int,
              workers: int = 2, ray_address: str | None = None,
              terrains: tuple[str, ...] = TERRAINS,
              ablation_terrains: tuple[str, ...] = ABLATION_TERRAINS,
              blind_baseline: Path = BLIND_BASELINE, report_only: bool = False,
              argv: list[str] | None = None, archive: Path | None = None) -> dict:
    """Train and score every run, score the baselines, and write the report
    (``studies.arms.report.write_report``). ``report_only``: train and score no run,
    collect the finished ones and the baselines ever scored (a stale baseline cache is
    scored again; one never scored is left out, and named on stderr). ``archive``: first
    restore the runs ``runs_dir`` lacks from it, and keep each run there once scored
    (``studies.arms.archive``); None: neither."""
    runs_dir = Path(runs_dir)
    start = time.perf_counter()
    if archive is not None:
        restore_missing(runs_dir, archive)
    if len({json.dumps(c.env_kwargs, sort_keys=True) for c in configs}) != 1:
        raise ValueError("every run of a study needs the same env_kwargs (the same courses)")
    # The baselines walk the runs' courses: the same seeds and the same length. Nothing
    # else in env_kwargs may shape a course, or the baselines would walk others.
    shaping = set(configs[0].env_kwargs) - BASELINE_ENV_KWARGS
    if shaping:
        raise ValueError(f"env_kwargs {sorted(shaping)} are not passed to the baselines, so "
                         "they would walk other courses than the runs; the study supports "
                         f"{sorted(BASELINE_ENV_KWARGS)}")
    course_length = float(configs[0].env_kwargs.get("course_length", 6.0))
    constants = best_blind_constants(blind_baseline, terrains)
    cache = str(runs_dir / "baselines")
    baseline_tasks = [(baseline_task, (name, candidate, t, test_episodes, cache, course_length))
                      for t in terrains
                      for name, candidate in (("nominal gait", [0.0, 0.0, 0.0]),
                                              ("best blind constant", constants[t]))]
    tasks = [(run_task, (dataclasses.asdict(c), str(runs_dir / run_name(c)), test_episodes,
                         terrains, ablation_terrains,
                         None if archive is None else str(archive))) for c in configs]
    baselines, results = train_and_score(
        tasks, baseline_tasks, [cache_file(cache, args[0], args[2]) for _, args in baseline_tasks],
        [f"{args[0]} on {args[2]}" for _, args in baseline_tasks],
        lambda: finished_runs(configs, runs_dir, test_episodes, terrains, ablation_terrains),
        report_only, workers, ray_address, runs_dir, archive)
    strip = estimated_strip(results, Path(out) / "frames.png",
                            "obstacles" if "obstacles" in terrains else terrains[-1])
    return write_report(results, baselines, out, planned=configs, test_episodes=test_episodes,
                        wall_seconds=time.perf_counter() - start, argv=argv, strip=strip)


def ladder_run_task(config_dict: dict, run_dir: str, test_episodes: int, levels: list[int],
                    archive: str | None = None) -> dict:
    """``run_task`` of the ladder design: train one run (or resume it, or take it as
    finished) and score its final policy on the ladder's test courses at ``levels``
    (``studies.arms.ladder_score``)."""
    import torch  # (deferred: the driver process needs no torch)

    torch.set_num_threads(1)
    config = TrainConfig(**config_dict)
    run = Path(run_dir)
    train_or_resume(config, run, None if archive is None else Path(archive))
    result = ladder_result(config, run, test_episodes, levels)
    if archive is not None:
        archive_run(run, Path(archive))
    return result


def run_ladder_study(configs: list[TrainConfig], runs_dir: Path, out: Path,
                     test_episodes: int, levels=LADDER_DEFAULTS["levels"], workers: int = 2,
                     ray_address: str | None = None,
                     blind_picks: Path | None = LADDER_BLIND_PICKS, report_only: bool = False,
                     argv: list[str] | None = None, archive: Path | None = None) -> dict:
    """``run_study`` of the ladder design: train and score every run, score the baselines
    on the same courses at every level, and write the report
    (``studies.arms.ladder_report``). ``blind_picks``: ``quadimpact-ladder-blind``'s
    results (missing: the shipped constant at every level)."""
    runs_dir, levels = Path(runs_dir), sorted(set(levels))
    start = time.perf_counter()
    if archive is not None:
        restore_missing(runs_dir, archive)
    kind = check_ladder_design(configs)
    picks = existing_picks(blind_picks)
    cache = str(runs_dir / "baselines")
    baseline_tasks = ladder_baseline_tasks(
        kind, levels, test_episodes, cache,
        float(configs[0].env_kwargs.get("course_length", 6.0)), picks)
    tasks = [(ladder_run_task, (dataclasses.asdict(c), str(runs_dir / run_name(c)),
                                test_episodes, levels,
                                None if archive is None else str(archive)))
             for c in configs]
    baselines, results = train_and_score(
        tasks, baseline_tasks,
        [cache_file(cache, args[0], ladder_label(kind, args[2])) for _, args in baseline_tasks],
        [f"{args[0]} at level {args[2]}" for _, args in baseline_tasks],
        lambda: finished_ladder_runs(configs, runs_dir, test_episodes, levels),
        report_only, workers, ray_address, runs_dir, archive)
    return write_ladder_report(results, baselines, out, planned=configs,
                               test_episodes=test_episodes, kind=kind, levels=levels,
                               wall_seconds=time.perf_counter() - start, argv=argv,
                               blind_picks=picks,
                               training_runs=training_curves(
                                   configs, runs_dir, {r["name"] for r in results}))


def run_progress(run: Path) -> tuple[list[dict], int | None]:
    """A run folder's validation curve so far (its evaluations.json, ``[]`` without one) and
    its newest checkpoint's env steps (where a resumed run goes on from; None before the
    first checkpoint)."""
    from agents.training import latest_checkpoint  # (deferred: SB3 and torch)

    curve_file = run / "evaluations.json"
    curve = json.loads(curve_file.read_text()) if curve_file.is_file() else []
    checkpoint = latest_checkpoint(run) if run.is_dir() else None
    return curve, (checkpoint[2] if checkpoint else None)


def training_curves(configs: list[TrainConfig], runs_dir: Path, finished: set[str]
                    ) -> list[dict]:
    """The validation curves of the planned runs not in ``finished`` (still training, or
    trained and not scored) that have at least one validation point: per run its
    ``name``, ``channel``, ``eval_freq``, ``planned`` steps, ``steps`` (the newest
    checkpoint's, where a resumed run goes on from; else the last validation's) and
    ``curve`` (its evaluations.json)."""
    out = []
    for config in configs:
        name = run_name(config)
        if name in finished:
            continue
        curve, checkpoint_steps = run_progress(Path(runs_dir) / name)
        if not curve:
            continue
        out.append({"name": name, "channel": config.channel, "eval_freq": config.eval_freq,
                    "planned": config.timesteps,
                    "steps": (checkpoint_steps if checkpoint_steps is not None
                              else int(curve[-1]["timesteps"])),
                    "curve": curve})
    return out


def study_status(configs: list[TrainConfig], runs_dir: Path, test_episodes: int,
                 terrains: tuple[str, ...] = TERRAINS,
                 ablation_terrains: tuple[str, ...] = ABLATION_TERRAINS,
                 variants: Callable[[str], list[tuple[str, str]]] | None = None
                 ) -> list[dict]:
    """Where each planned run stands, read from its folder (nothing is trained or scored):
    ``state`` ("scored", "trained", "training" or "not started"), ``steps`` (finished, or
    the newest checkpoint's, 0 before the first: where a resumed run goes on from), the last
    validation point and the run's median training rate
    (``studies.common.training_segments``). ``variants``: channel -> the (variant,
    terrain) pairs a run is scored on (default ``test_variants`` of ``terrains``; the
    ladder design's: ``studies.arms.ladder_score.variants_for``)."""
    if variants is None:
        def variants(channel: str) -> list[tuple[str, str]]:
            return test_variants(channel, terrains, ablation_terrains)

    rows = []
    for config in configs:
        run = Path(runs_dir) / run_name(config)
        curve, checkpoint_steps = run_progress(run)
        if (steps := finished_steps(run)) >= config.timesteps:
            state = ("scored" if run_scored(config, run, test_episodes,
                                            variants(config.channel)) else "trained")
        else:  # a started run without a checkpoint yet would start again from 0
            steps = checkpoint_steps or 0
            state = ("training" if checkpoint_steps is not None
                     or (run / "config.json").is_file() else "not started")
        rows.append({"run": run_name(config), "state": state, "steps": steps,
                     "planned": config.timesteps,
                     "validation": ({k: curve[-1][k] for k in ("timesteps", "success_rate")}
                                    if curve else None),
                     "steps_per_s": median_rate(run_segments(run))})
    return rows


def status_markdown(rows: list[dict], workers: int) -> str:
    """``study_status`` as a table, with the time left at the runs' median rate."""
    lines = ["| run | state | env steps | last validation success | env steps/s |",
             "|---|---|---|---|---|"]
    for r in rows:
        v, rate = r["validation"], r["steps_per_s"]
        last = "-" if v is None else f"{v['success_rate']:.2f} at {v['timesteps']:,}"
        lines.append(f"| {r['run']} | {r['state']} | {r['steps']:,} of {r['planned']:,} | "
                     f"{last} | {'-' if rate is None else f'{rate:.0f}'} |")
    rates = [r["steps_per_s"] for r in rows if r["steps_per_s"]]
    left = sum(max(r["planned"] - r["steps"], 0) for r in rows)
    done = sum(r["state"] == "scored" for r in rows)
    lines += ["", f"{done} of {len(rows)} runs scored; {left:,} env steps to train"]
    if rates and left:
        rate = float(np.median(rates))
        lines[-1] += (f": ~{left / (rate * workers) / 3600:.1f} h of training at {rate:.0f} "
                      f"env steps/s per run (the runs' median), {workers} at a time (test "
                      "scoring not included)")
    return "\n".join(lines) + "\n"


def estimated_strip(results: list[dict], path: Path, terrain: str) -> dict | None:
    """The frame strip (``studies.arms.figures.collision_strip``) of the estimated run
    with the best mean test success over terrains among those with a policy; None without
    one, or without a collision on its first courses."""
    # (A run recovered from a report has no policy to run.)
    estimated = [r for r in results if r["config"]["channel"] == "estimated"
                 and has_policy(Path(r["run_dir"]))]
    if not estimated:
        return None

    def success(r: dict) -> float:
        rows = [row for by_terrain in r["test"]["policy"].values() for row in by_terrain]
        return sum(row["success"] for row in rows) / len(rows)

    best = max(estimated, key=success)
    shown = collision_strip(Path(best["run_dir"]), path, terrain, courses=10)
    return None if shown is None else {"run": best["name"], **shown}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    d = STUDY_DEFAULTS
    parser.add_argument("--seeds", type=int, default=d["seeds"])
    parser.add_argument("--timesteps", type=int, default=d["timesteps"], help="per run")
    parser.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS))
    parser.add_argument("--algo", choices=ALGOS, default="ppo",
                        help="the study's algorithm (others than PPO: pilots)")
    parser.add_argument("--test-episodes", type=int, default=d["test_episodes"],
                        help="test courses per terrain, the same for every run")
    parser.add_argument("--terrains", nargs="+", choices=TERRAINS, default=list(TERRAINS))
    parser.add_argument("--eval-freq", type=int, default=d["eval_freq"],
                        help="env steps between validation evaluations (learning curve)")
    parser.add_argument("--eval-episodes", type=int, default=d["eval_episodes"])
    parser.add_argument("--checkpoint-freq", type=int, default=d["checkpoint_freq"],
                        help="env steps between checkpoints (what a killed run loses)")
    parser.add_argument("--blind-baseline", type=Path, default=BLIND_BASELINE,
                        help="quadimpact-blind-baseline's report folder (or its results.json)")
    parser.add_argument("--base-action", choices=("best-blind", "nominal"),
                        default="best-blind",
                        help="what every arm's zero action means: the best blind constant "
                             "on mixed (its policies learn a residual on it) or the nominal "
                             "trot")
    parser.add_argument("--estimator", default=None,
                        help="the registered contact estimator behind the estimated arm "
                             "(estimator.registry); None: TrainConfig's default")
    parser.add_argument("--out", type=Path, default=Path("results/study"))
    parser.add_argument("--runs", type=Path, default=Path("runs/study"),
                        help="the run folders (not kept in git: the archive is, see "
                             "--archive-dir)")
    parser.add_argument("--workers", type=int, default=2, help="local processes at a time")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run as Ray tasks on the cluster at ADDRESS ('auto' to find it)")
    parser.add_argument("--report", action="store_true",
                        help="write the results of the finished runs; train nothing")
    parser.add_argument("--status", action="store_true",
                        help="print where each run stands and the time left; train nothing")
    parser.add_argument("--archive-dir", type=Path, default=None,
                        help="where the runs are kept in git (studies.arms.archive; "
                             "default OUT/runs): restored from when --runs lacks them, "
                             "written once scored")
    parser.add_argument("--archive-now", action="store_true",
                        help="archive every run's progress now (an unfinished run's newest "
                             "checkpoint: commit it to resume elsewhere); train nothing")
    parser.add_argument("--ladder", choices=LADDER_KINDS, default=None,
                        help="the ladder design (studies.arms.ladder_score): every arm trains "
                             "with the leveling reflex on this kind's terrain ladder, scored "
                             "per level; its own defaults (arms blind estimated true, 2 M "
                             "steps, 20 test courses per level, --runs runs/study_ladder, "
                             "--out results/study_ladder)")
    parser.add_argument("--levels", type=int, nargs="+", default=None,
                        help="--ladder: the ladder levels the runs are scored at (default: "
                             "every level)")
    parser.add_argument("--blind-picks", type=Path, default=LADDER_BLIND_PICKS,
                        help="--ladder: quadimpact-ladder-blind's results, the per-level picks "
                             "of the best blind baseline with the reflex")
    if parser.parse_known_args(argv)[0].ladder is not None:  # the ladder design's defaults
        ladder = LADDER_DEFAULTS
        parser.set_defaults(**{k: ladder[k] for k in ("seeds", "timesteps", "eval_freq",
                                                      "eval_episodes", "checkpoint_freq",
                                                      "test_episodes")},
                            arms=list(LADDER_ARMS), runs=Path(ladder["runs"]),
                            out=Path(ladder["out"]))
    args = parser.parse_args(argv)
    if min(args.seeds, args.timesteps, args.test_episodes, args.workers, args.eval_freq,
           args.eval_episodes, args.checkpoint_freq) < 1:
        parser.error("counts and frequencies must be >= 1")
    if args.test_episodes < 2:
        parser.error("--test-episodes must be >= 2 (an interval needs two courses)")
    if args.ladder is None and args.levels is not None:
        parser.error("--levels needs --ladder")
    if args.ladder is not None and args.terrains != list(TERRAINS):
        parser.error("--terrains is not an option of the ladder design (see --levels)")
    try:
        levels = sorted({check_level(k) for k in args.levels or LADDER_DEFAULTS["levels"]})
    except ValueError as error:
        parser.error(str(error))
    base = (best_blind_constants(args.blind_baseline, ("mixed",))["mixed"]
            if args.base_action == "best-blind" else None)
    if args.ladder is None:
        configs = study_configs(args.seeds, args.timesteps, args.arms, args.eval_freq,
                                args.eval_episodes, args.checkpoint_freq, base_action=base,
                                algo=args.algo, estimator=args.estimator)
    else:
        configs = ladder_configs(args.seeds, args.timesteps, args.ladder, args.arms,
                                 args.eval_freq, args.eval_episodes, args.checkpoint_freq,
                                 base_action=base, algo=args.algo, estimator=args.estimator)
    archive = args.archive_dir or args.out / ARCHIVE_NAME
    if args.archive_now or args.status:  # (run_study restores for the rest)
        restore_missing(args.runs, archive)
    if args.archive_now:
        for config in configs:
            entry = archive_run(args.runs / run_name(config), archive)
            if entry is not None:
                print(f"{entry}: {run_steps(entry):,} steps")
        # The baselines' scores too: a study cut short before its last run would else
        # score them again in the next session.
        archive_baselines(args.runs, archive)
        return
    command = ["python", "-m", "studies.arms", *(argv if argv is not None else sys.argv[1:])]
    if args.ladder is not None:
        if args.status:
            print(status_markdown(study_status(configs, args.runs, args.test_episodes,
                                               variants=variants_for(args.ladder, levels)),
                                  args.workers), end="")
            return
        run_ladder_study(configs, args.runs, args.out, args.test_episodes, levels,
                         args.workers, args.ray, blind_picks=args.blind_picks,
                         report_only=args.report, argv=command, archive=archive)
        return
    if args.status:
        print(status_markdown(study_status(configs, args.runs, args.test_episodes,
                                           tuple(args.terrains)), args.workers), end="")
        return
    run_study(configs, args.runs, args.out, args.test_episodes, args.workers, args.ray,
              tuple(args.terrains), blind_baseline=args.blind_baseline,
              report_only=args.report, archive=archive, argv=command)


if __name__ == "__main__":
    main()
