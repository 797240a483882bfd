"""The arms study's design: its arms, ablations and preregistered hypothesis, its default
budget, the run configs and names, and where scores are cached. Constants and pure
helpers, which the study's other modules (``archive``, ``report``, ``figures``, ``run``)
and ``studies.ship`` read; it imports none of them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from agents.config import TrainConfig
from estimator.fileio import atomic_path
from studies.common import ROW_KEYS, TEST_SEED_BASE, checkout_results

ARMS = ("blind", "currents", "estimated", "true")
# The order runs start in, within each seed: the primary comparison's arms first.
RUN_ORDER = ("estimated", "blind", "true", "currents")
TRAIN_ENV = "QuadImpactEvents-v0"
# Test-time ablations of the estimated arm: env keyword arguments replacing its own.
ABLATIONS: dict[str, dict] = {"shuffled channel": {"shuffle_channel": True},
                              "shuffled features": {"shuffle_channel": "features"},
                              "true channel swapped in": {"channel": "true"}}
ABLATION_TERRAINS = ("steps", "mixed")
# The blind-baseline search whose best constants the study scores (and, by default, whose
# mixed pick its policies learn a residual on), resolved in the checkout.
BLIND_BASELINE = checkout_results("blind_baseline")
# Declared before the runs (issue 14): the one test the study stands or falls by.
PRIMARY_HYPOTHESIS = {
    "a": "estimated", "b": "blind", "terrain": "mixed", "metric": "success",
    "alternative": "greater", "alpha": 0.05, "test": "Welch's t-test on the seed means",
    "statement": "the estimated arm's success rate on the mixed test courses is higher than "
                 "the blind arm's (one-sided, alpha 0.05, Welch over seeds)",
}
STUDY_DEFAULTS = {"seeds": 5, "timesteps": 1_000_000, "eval_freq": 50_000,
                  "eval_episodes": 10, "checkpoint_freq": 50_000, "test_episodes": 100}


def study_configs(seeds: int, timesteps: int, arms: Iterable[str] = ARMS,
                  eval_freq: int | None = None, eval_episodes: int = 10,
                  checkpoint_freq: int | None = None, base_action: list[float] | None = None,
                  estimator: str | None = None, **overrides) -> list[TrainConfig]:
    """One config per (arm, seed) with equal budgets, seed by seed (arms in ``RUN_ORDER``);
    one env per run (runs run side by side instead). ``base_action``: the swing constant
    every arm's policy learns a residual on (the env's ``base_action``), or None;
    ``estimator``: the registered estimator behind every arm's estimate (``TrainConfig``'s
    default if None)."""
    arms = tuple(arms)
    unknown = set(arms) - set(ARMS)
    if unknown:
        raise ValueError(f"unknown arms {sorted(unknown)}; choose from {ARMS}")
    if base_action is not None:
        overrides["env_kwargs"] = {**overrides.get("env_kwargs", {}),
                                   "base_action": [float(v) for v in base_action]}
    if estimator is not None:
        overrides["estimator"] = estimator
    settings = {"env_id": TRAIN_ENV, "curriculum": True, "timesteps": timesteps, "n_envs": 1,
                "eval_freq": eval_freq or max(timesteps // 20, 1),
                "eval_episodes": eval_episodes,
                "checkpoint_freq": checkpoint_freq or max(timesteps // 20, 1), **overrides}
    return [TrainConfig(channel=arm, seed=seed, **settings)
            for seed in range(seeds) for arm in sorted(arms, key=RUN_ORDER.index)]


def run_name(config: TrainConfig) -> str:
    """``ARM-sSEED``, with the algorithm in front when it is not PPO (a pilot)."""
    prefix = "" if config.algo == "ppo" else f"{config.algo}-"
    return f"{prefix}{config.channel}-s{config.seed}"


def test_variants(channel: str, terrains: tuple[str, ...],
                  ablation_terrains: tuple[str, ...]) -> list[tuple[str, str]]:
    """(variant, terrain) pairs a run of ``channel`` is scored on: "policy" everywhere,
    the estimated arm's ablations on ``ablation_terrains``."""
    pairs = [("policy", t) for t in terrains]
    if channel == "estimated":
        pairs += [(v, t) for v in ABLATIONS for t in ablation_terrains if t in terrains]
    return pairs


# The runs' env_kwargs a study accepts: the baselines walk the same course length, and act
# the constant themselves (base_action is the runs' residual base, not a course's shape).
BASELINE_ENV_KWARGS = {"course_length", "base_action"}


def cache_file(folder: Path | str, name: str, terrain: str) -> Path:
    """Where a score of ``name`` (a test variant or a baseline) on ``terrain`` is cached."""
    return Path(folder) / f"{name.replace(' ', '_')}__{terrain}.json"


def cached_baseline(path: Path, episodes: int, candidate, course_length: float
                    ) -> dict | None:
    """A baseline's cached score at ``path`` if it walked the study's ``episodes`` test
    courses with this ``candidate`` and ``course_length``, and its rows hold every one of
    ``ROW_KEYS`` (files from before fall_reason are scored again); else None."""
    if not path.is_file():
        return None
    cached = json.loads(path.read_text())
    same = (cached["episodes"], cached["candidate"], cached["course_length"]) == (
        episodes, candidate, course_length)
    if (same and on_test_courses(cached["rows"], episodes)
            and all(set(ROW_KEYS) <= set(row) for row in cached["rows"])):
        return cached
    return None


def save_baseline(path: Path, result: dict) -> dict:
    """Write a baseline's score to its cache file ``path`` (atomically); returns it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(result))
    return result


def score_path(run: Path, variant: str, terrain: str) -> Path:
    return cache_file(run / "test", variant, terrain)


def on_test_courses(rows: list[dict], episodes: int) -> bool:
    """Whether ``rows`` are the study's ``episodes`` test courses, in order (seeds
    ``TEST_SEED_BASE + i``)."""
    return [row.get("seed") for row in rows] == [TEST_SEED_BASE + i for i in range(episodes)]


def cached_score(path: Path, episodes: int, timesteps: int, variant: str = "policy"
                 ) -> dict | None:
    """A score file's content if it scored the study's ``episodes`` test courses with the
    policy at this many training steps, under ``variant``'s env overrides as
    ``ABLATIONS`` now has them, else None. (Files from before the overrides were recorded
    were written under today's entries: none has changed since the study began.)"""
    if not path.is_file():
        return None
    cached = json.loads(path.read_text())
    expected = ABLATIONS.get(variant, {})
    fresh = ((cached["episodes"], cached["timesteps"]) == (episodes, timesteps)
             and cached.get("overrides", expected) == expected)
    return cached if fresh and on_test_courses(cached["rows"], episodes) else None



def finished_steps(run: Path) -> int:
    """The env steps a run folder's training finished at (its summary.json), 0 before."""
    summary = run / "summary.json"
    return int(json.loads(summary.read_text())["timesteps"]) if summary.is_file() else 0


def run_scored(config: TrainConfig, run: Path, test_episodes: int,
               variants: Iterable[tuple[str, str]]) -> bool:
    """Whether the run of ``config`` in folder ``run`` finished its budget and has a fresh
    score (``cached_score``) of every (variant, terrain) pair in ``variants``."""
    steps = finished_steps(run)
    return steps >= config.timesteps and all(
        cached_score(score_path(run, v, t), test_episodes, steps, v) is not None
        for v, t in variants)

# ------------------------------------------------------------------ the ladder design
# The arms study on the terrain ladder (issue 33: "the study on the ladder, with power"),
# ``python -m studies.arms --ladder mixed``. Every arm trains with the IMU leveling reflex on
# the ladder of one kind (TrainConfig.ladder, the env's adaptive level curriculum from
# TrainConfig's start level), each policy a residual on the same base action as above; each
# run's final policy then walks the ladder's test courses at every level.

LADDER_ARMS = ("blind", "estimated", "true")
# The estimated arm's test-time ablations on the ladder: ABLATIONS' entries of these names
# (the same env overrides; "shuffled features", a diagnostic outside the first study's
# preregistration, is left out of this one's plan).
LADDER_ABLATIONS = ("shuffled channel", "true channel swapped in")
LADDER_DEFAULTS = {"seeds": 5, "timesteps": 2_000_000, "eval_freq": 50_000,
                   "eval_episodes": 10, "checkpoint_freq": 50_000, "test_episodes": 20,
                   "levels": tuple(range(15)), "runs": "runs/study_ladder",
                   "out": "results/study_ladder"}
# The per-level CMA-ES picks of quadimpact-ladder-blind (the best blind controller with the
# reflex where a level was searched; the shipped mixed constant elsewhere).
LADDER_BLIND_PICKS = checkout_results("ladder_blind")
# The success a level needs to count as reached (studies.stats.level_reached).
LEVEL_THRESHOLD = 0.5
# Declared before any run of the ladder design (issue 33). The metric is per run: its level
# reached, the highest ladder level whose success over the unseen test courses (seeds
# TEST_SEED_BASE + i, the same for every run) is at least LEVEL_THRESHOLD. The unit is the
# seed. The test is an exact permutation test of the difference in mean level reached
# (every one of the C(10, 5) = 252 splits of 5 + 5 seeds), not Welch's t-test: a level
# reached is a small integer, often tied across seeds and bounded by the ladder (0..14), so
# an arm's seeds may show no spread at all, where Welch's t is undefined, and with 5 seeds a
# side its normal approximation has nothing to lean on; the permutation test needs only
# that the seeds are exchangeable under the null (the arms train alike), and is exact at
# any sample size (its smallest p, 1/252, is well below alpha). Welch's p is reported beside
# it as a check, not as the test.
LADDER_PRIMARY_HYPOTHESIS = {
    "a": "estimated", "b": "blind", "kind": "mixed", "metric": "level reached",
    "threshold": LEVEL_THRESHOLD, "alternative": "greater", "alpha": 0.05,
    "test": "exact permutation test of the difference in mean level reached over seeds",
    "check": "Welch's t-test on the seeds' levels reached (reported, not the test)",
    "statement": "the estimated arm's terrain level reached (the highest ladder level with "
                 "success >= 0.5 on the unseen test courses, per run) is higher than the "
                 "blind arm's (one-sided, alpha 0.05, exact permutation test over seeds)",
}
# The secondary comparisons, declared with it (reported, none a verdict of the study): each
# (a, b, alternative) on the per-run levels reached. Against a baseline (one controller, no
# seeds) the test is the exact sign-flip test of the seeds' levels minus its level; an
# ablation is paired with its runs (the exact sign-flip test of the per-run differences).
# The row of the best of the study's four blind baselines at each level (the one with the
# highest success on that level's test courses; ``studies.arms.ladder_report``).
STRONGEST_BLIND = "strongest blind"
LADDER_SECONDARY = (
    ("estimated", "true", "two-sided"),
    ("estimated", "best blind + reflex", "greater"),
    ("estimated", STRONGEST_BLIND, "greater"),
    ("true", "blind", "greater"),
    ("estimated", "estimated, shuffled channel", "greater"),
    ("estimated", "estimated, true channel swapped in", "two-sided"),
)
# The targets: the estimated arm at least MIN_LEVEL_GAIN levels above the best blind
# controller with the reflex, with p < alpha (the sign-flip test above), and within
# MAX_LEVEL_GAP_TO_TRUE levels of the true arm (mean levels reached).
LADDER_TARGETS = {"min_level_gain": 2, "over": STRONGEST_BLIND, "alpha": 0.05,
                  "max_level_gap_to_true": 1}
# Changes to the declarations above after the runs began, each before any run was scored
# (no test outcome of any arm had been seen). The primary hypothesis has not changed.
LADDER_AMENDMENTS = (
    {"date": "2026-12-25", "runs_scored": 0,
     "change": "three more blind baselines (the shipped constant with and without the "
               "reflex, the blind pick without it) and the strongest-blind row, the best of "
               "the four blind baselines at each level on its test courses; the comparison "
               "estimated - strongest blind added to LADDER_SECONDARY, and the first target "
               "measured over it instead of over best blind + reflex",
     "why": "on quadimpact-ladder's test courses the shipped constant with the reflex beat "
            "the level-6 pick (0.80 against 0.60), so no single blind controller is the "
            "strongest at every level; choosing the best on the test courses favours the "
            "blind side, so a gain over it is conservative"},
)


def ladder_configs(seeds: int, timesteps: int, kind: str = "mixed",
                   arms: Iterable[str] = LADDER_ARMS, eval_freq: int | None = None,
                   eval_episodes: int = 10, checkpoint_freq: int | None = None,
                   base_action: list[float] | None = None, estimator: str | None = None,
                   **overrides) -> list[TrainConfig]:
    """``study_configs`` on the ladder of ``kind``: every run with the leveling reflex
    (``env_kwargs["leveling"]``), on the ladder (``TrainConfig.ladder``, the env's adaptive
    level curriculum), its validation courses at ``TrainConfig.eval_levels``."""
    overrides["env_kwargs"] = {**overrides.get("env_kwargs", {}), "leveling": True}
    return study_configs(seeds, timesteps, arms, eval_freq, eval_episodes, checkpoint_freq,
                         base_action=base_action, estimator=estimator, ladder=kind,
                         **overrides)


def ladder_label(kind: str, level: int) -> str:
    """The name a score on (kind, level) is cached and reported under: ``KIND-LEVEL``."""
    return f"{kind}-{int(level)}"


def ladder_variants(channel: str, labels: Iterable[str],
                    ablations: Iterable[str] = LADDER_ABLATIONS) -> list[tuple[str, str]]:
    """(variant, label) pairs a ladder run of ``channel`` is scored on: "policy" at every
    label (``ladder_label``), the estimated arm's ``ablations`` too."""
    labels = list(labels)
    pairs = [("policy", label) for label in labels]
    if channel == "estimated":
        pairs += [(v, label) for v in ablations for label in labels]
    return pairs
