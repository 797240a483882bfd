"""The arms study on the terrain ladder (issue 33): scoring its runs, and its baselines.

The ladder design (``studies.arms.design.ladder_configs``, run by ``python -m studies.arms
--ladder KIND``, ``studies.arms.run``): every arm trains with the leveling reflex on the
ladder of one kind, the env's adaptive level curriculum moving each training env's level,
each policy a residual on the study's base action. Each run's final policy then walks the
ladder's test courses (seeds ``TEST_SEED_BASE + i``, the same for every run and baseline) at
every level of ``--levels``, each (variant, level) cached in
``RUN/test/VARIANT__KIND-LEVEL.json``; the estimated arm's ablations (``LADDER_ABLATIONS``)
on the same courses. The baselines, on the same courses, are ``studies.ladder``'s
controllers: the nominal gait; the blind pick per level with the reflex ("best blind +
reflex": ``quadimpact-ladder-blind``'s pick of the level where it searched one, else the
shipped mixed constant) and without it; and the shipped constant with and without the
reflex. The report adds the best of those four blind controllers at each level. Training
and resuming are the study's own (``studies.arms.run``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

from agents.config import TrainConfig, best_blind_action
from estimator.fileio import atomic_path
from studies.arms.design import (
    ABLATIONS,
    BASELINE_ENV_KWARGS,
    LADDER_ABLATIONS,
    cache_file,
    cached_baseline,
    cached_score,
    ladder_label,
    ladder_variants,
    run_name,
    run_scored,
    save_baseline,
    score_path,
)
from studies.common import ROW_KEYS, TEST_SEED_BASE, outcome_rows

# The baselines, by their report name: (the studies.ladder controller it is, whether it acts
# the level's searched pick where quadimpact-ladder-blind has one, else the shipped mixed
# constant). The last three were added before any run of the study was scored (see
# ``studies.arms.design.LADDER_AMENDMENTS``): on the test courses of ``quadimpact-ladder`` the
# shipped constant beat the level-6 pick, so the strongest blind controller of a level is
# not known in advance.
LADDER_BASELINES = {"nominal gait": ("nominal", False),
                    "best blind + reflex": ("blind+reflex", True),
                    "shipped constant + reflex": ("blind+reflex", False),
                    "blind pick": ("blind", True),
                    "shipped constant": ("blind", False)}
# The blind controllers the strongest-blind row (``studies.arms.ladder_report``) takes the
# best of at each level.
BLIND_BASELINES = tuple(name for name, (controller, _) in LADDER_BASELINES.items()
                        if controller != "nominal")
# The runs' env_kwargs the ladder design accepts: the study's, and the reflex, which the
# baseline of the best blind controller has too (it shapes no course).
LADDER_ENV_KWARGS = BASELINE_ENV_KWARGS | {"leveling"}


def labels_of(kind: str, levels) -> list[str]:
    return [ladder_label(kind, level) for level in levels]


def variants_for(kind: str, levels) -> Callable[[str], list[tuple[str, str]]]:
    """channel -> the (variant, label) pairs a run is scored on (``study_status``'s)."""
    labels = labels_of(kind, levels)
    return lambda channel: ladder_variants(channel, labels, LADDER_ABLATIONS)


def score_ladder_variant(run: Path, variant: str, kind: str, levels: list[int],
                         episodes: int) -> dict[str, list[dict]]:
    """label -> rows: the run's final policy under ``variant`` on the ladder's test courses
    at each of ``levels``; each level's rows cached in ``RUN/test/VARIANT__KIND-LEVEL.json``
    as soon as scored (scored again if the run trained on since)."""
    from agents.policy import SavedPolicy  # (deferred: SB3 and torch)
    from agents.rollout import run_episode

    timesteps = json.loads((run / "summary.json").read_text())["timesteps"]
    overrides = ABLATIONS.get(variant, {})
    out: dict[str, list[dict]] = {}
    env = policy = None
    for level in levels:
        label = ladder_label(kind, level)
        path = score_path(run, variant, label)
        cached = cached_score(path, episodes, timesteps, variant)
        if cached is not None:
            out[label] = cached["rows"]
            continue
        start = time.perf_counter()
        if env is None:
            saved = SavedPolicy(run, "final")
            env = saved.make_env(ladder=kind, level=level, **overrides)
            policy = saved.bind(env, other_arm="channel" in overrides)
        rows = outcome_rows(run_episode(env, policy, TEST_SEED_BASE + i, {"level": level})
                            for i in range(episodes))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps({"episodes": episodes, "timesteps": timesteps,
                                       "first_seed": TEST_SEED_BASE, "kind": kind,
                                       "level": level, "overrides": overrides,
                                       "seconds": time.perf_counter() - start, "rows": rows}))
        out[label] = rows
    if env is not None:
        env.close()
    return out


def ladder_result(config: TrainConfig, run: Path, test_episodes: int,
                  levels: list[int]) -> dict:
    """A trained run's result (``studies.arms.run.run_task``'s, its ``test`` keyed by
    variant and then ``ladder_label``), its final policy scored on the ladder where no
    score is cached yet."""
    summary = json.loads((run / "summary.json").read_text())
    start = time.perf_counter()
    variants = dict.fromkeys(v for v, _ in variants_for(config.ladder, levels)(config.channel))
    test = {v: score_ladder_variant(run, v, config.ladder, list(levels), test_episodes)
            for v in variants}
    curve = json.loads((run / "evaluations.json").read_text())
    return {"name": run_name(config), "run_dir": str(run),
            "config": dataclasses.asdict(config), "train": summary, "curve": curve,
            "test": test, "test_seconds_now": time.perf_counter() - start}


def baseline_candidate(name: str, kind: str, level: int, picks: str | None) -> list[float]:
    """What a baseline acts at ``level``: the nominal gait zero; a blind controller the
    level's searched pick of its reflex setting (12 numbers), if it takes one and there is
    one, else the shipped constant (3)."""
    from studies.ladder import blind_pick

    controller, searched = LADDER_BASELINES[name]
    if controller == "nominal":
        return [0.0, 0.0, 0.0]
    pick = blind_pick(picks, kind, level, controller.endswith("+reflex")) if searched else None
    return list(pick) if pick is not None else list(best_blind_action("mixed"))


def ladder_baseline_task(name: str, kind: str, level: int, episodes: int, cache: str,
                         course_length: float, picks: str | None) -> dict:
    """A baseline (``LADDER_BASELINES``) on the test courses at ``level``, through
    ``studies.ladder.run_course``; cached in ``cache`` (a cache of other courses, another
    candidate or length, or rows missing any of ``ROW_KEYS``, is scored again)."""
    from studies.ladder import run_course

    label = ladder_label(kind, level)
    candidate = baseline_candidate(name, kind, level, picks)
    path = cache_file(cache, name, label)
    cached = cached_baseline(path, episodes, candidate, course_length)
    if cached is not None:
        return cached
    controller, searched = LADDER_BASELINES[name]
    rows = [run_course(controller, kind, level, TEST_SEED_BASE + i,
                       picks if searched else None, course_length) for i in range(episodes)]
    return save_baseline(path, {
        "name": name, "terrain": label, "kind": kind, "level": level,
        "candidate": candidate, "searched_pick": rows[0]["searched_pick"],
        "episodes": episodes, "course_length": course_length,
        "rows": [{key: r[key] for key in ROW_KEYS} for r in rows]})


def finished_ladder_runs(configs: list[TrainConfig], runs_dir: Path, test_episodes: int,
                         levels: list[int]) -> list[dict]:
    """``ladder_run_task``'s results of the runs already trained and scored (none is
    trained or scored here)."""
    results = []
    for config in configs:
        run = Path(runs_dir) / run_name(config)
        if not run_scored(config, run, test_episodes,
                          variants_for(config.ladder, levels)(config.channel)):
            continue
        results.append(ladder_result(config, run, test_episodes, levels))
    return results


def check_ladder_design(configs: list[TrainConfig]) -> str:
    """The ladder kind every run shares; ValueError if the runs would walk other courses
    than each other or than the baselines."""
    if not configs:
        raise ValueError("a ladder study needs at least one run")
    kinds = {c.ladder for c in configs}
    if len(kinds) != 1 or None in kinds:
        raise ValueError(f"every run of a ladder study needs the same ladder, got {kinds}")
    if len({json.dumps(c.env_kwargs, sort_keys=True) for c in configs}) != 1:
        raise ValueError("every run of a study needs the same env_kwargs (the same courses)")
    shaping = set(configs[0].env_kwargs) - LADDER_ENV_KWARGS
    if shaping:
        raise ValueError(f"env_kwargs {sorted(shaping)} are not passed to the baselines, so "
                         "they would walk other courses than the runs; the ladder study "
                         f"supports {sorted(LADDER_ENV_KWARGS)}")
    return kinds.pop()


def ladder_baseline_tasks(kind: str, levels: list[int], test_episodes: int, cache: str,
                          course_length: float, picks: str | None) -> list[tuple]:
    """(function, arguments) of every baseline at every level."""
    return [(ladder_baseline_task, (name, kind, level, test_episodes, cache, course_length,
                                    picks))
            for level in levels for name in LADDER_BASELINES]


def existing_picks(blind_picks: Path | str | None) -> str | None:
    """``blind_picks`` as ``studies.ladder.blind_pick`` takes it, None when missing (then
    the shipped constant at every level)."""
    if blind_picks is None or not Path(blind_picks).exists():
        return None
    return str(blind_picks)
