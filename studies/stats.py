"""Every statistic of the studies: intervals and tests over courses, and over seeds and
courses.

One set of courses (a controller, a baseline, one policy): ``bootstrap_interval``, the mean
over courses with its percentile bootstrap interval, paired course by course for a
difference.

A study arm is ``seeds`` runs, each scored on the same test courses, so an outcome is a
list (one entry per seed) of arrays (one value per course, e.g. 1.0 for a success, in the
courses' order). Two sources of spread: the seed (training luck) and the course (terrain
luck), and they are crossed: every seed of every arm walks the same courses. The
bootstrap is therefore the pigeonhole bootstrap of a crossed design (Owen 2007, slightly
conservative): each replicate draws the seeds with replacement and, apart from them, one
multiset of courses that every drawn seed walks, of both arms in a comparison, so that a
course's difficulty cancels in a difference. Values that are not crossed (a run's
learning-curve points) are resampled nested: each drawn seed's own values drawn again, for
each draw independently. Two rows from the same runs (an ablation of an arm) are paired:
one seed draw serves both. The t-test sees only the seed means (Welch's, or the paired t
for rows of the same runs), which is what a study with few seeds can honestly claim. A
report draws each figure's bootstrap from ``report_rng`` of the figure's labels.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_RESAMPLES = 10_000
CONFIDENCE = 0.95
DESIGNS = ("crossed", "nested")
ALTERNATIVES = ("greater", "less", "two-sided")
REPORT_SEED = 0


def bootstrap_interval(values: np.ndarray, seed: int = 0, paired_with: np.ndarray | None
                       = None) -> tuple[float, float, float]:
    """(mean, low, high): the mean over courses with its 95 % percentile bootstrap interval
    (scipy.stats.bootstrap, 5000 resamples, seeded); with ``paired_with``, of the mean
    difference values - paired_with over the same courses."""
    values = np.asarray(values, dtype=float)
    data = values if paired_with is None else values - np.asarray(paired_with, dtype=float)
    if np.all(data == data[0]):  # no spread: the interval is the point
        return float(data[0]), float(data[0]), float(data[0])
    res = stats.bootstrap((data,), np.mean, n_resamples=5000, method="percentile",
                          random_state=np.random.default_rng(seed))
    interval = res.confidence_interval
    return float(data.mean()), float(interval.low), float(interval.high)


def report_rng(*labels: str) -> np.random.Generator:
    """The bootstrap's random source for one figure, seeded by ``REPORT_SEED`` and the
    figure's labels (e.g. terrain, row, metric), so that adding a row or a comparison to
    the report leaves every other interval as it was."""
    return np.random.default_rng([REPORT_SEED, *(zlib.crc32(label.encode()) for label in labels)])


def _checked(outcomes: Sequence[Sequence[float]], name: str) -> list[np.ndarray]:
    arrays = [np.asarray(o, dtype=float) for o in outcomes]
    if not arrays or any(a.ndim != 1 or a.size == 0 for a in arrays):
        raise ValueError(f"{name}: need at least one seed, each with a 1-D array of at least "
                         "one course outcome")
    if any(not np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{name}: outcomes must be finite")
    return arrays


def seed_picks(n_seeds: int, rng: np.random.Generator,
               resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """(resamples, n_seeds) seed indices drawn with replacement."""
    return rng.integers(0, n_seeds, size=(resamples, n_seeds))


def course_counts(n_courses: int, rng: np.random.Generator,
                  resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """(resamples, n_courses) ints: how often each course is drawn in a resample of the
    courses with replacement (each row sums to n_courses)."""
    return rng.multinomial(n_courses, np.full(n_courses, 1.0 / n_courses), size=resamples)


def crossed_means(outcomes: Sequence[Sequence[float]], counts: np.ndarray,
                  picks: np.ndarray) -> np.ndarray:
    """Replicates (resamples,) of the arm's mean (over seeds of the course means) with the
    courses of ``course_counts`` and the seeds of ``seed_picks``; every seed needs the
    same courses in the same order."""
    arrays = _checked(outcomes, "crossed_means")
    if len({a.size for a in arrays}) != 1 or arrays[0].size != counts.shape[1]:
        raise ValueError("crossed_means: every seed needs the same courses "
                         f"({counts.shape[1]}); got {[a.size for a in arrays]}")
    if picks.shape != (counts.shape[0], len(arrays)) or picks.max() >= len(arrays):
        raise ValueError(f"crossed_means: picks {picks.shape} do not fit "
                         f"{counts.shape[0]} resamples of {len(arrays)} seeds")
    seed_means = counts @ np.stack(arrays).T / counts.shape[1]  # (resamples, seeds)
    return np.take_along_axis(seed_means, picks, axis=1).mean(axis=1)


def nested_means(outcomes: Sequence[Sequence[float]], rng: np.random.Generator,
                 picks: np.ndarray) -> np.ndarray:
    """Replicates (resamples,) of the arm's mean with the seeds of ``picks`` (from
    ``seed_picks``), each drawn seed's values drawn again with replacement, independently
    for every draw (a seed drawn twice gets two resamples)."""
    arrays = _checked(outcomes, "nested_means")
    if picks.ndim != 2 or picks.shape[1] != len(arrays) or picks.max() >= len(arrays):
        raise ValueError(f"nested_means: picks {picks.shape} do not fit {len(arrays)} seeds")
    total = np.zeros(picks.shape[0])
    for slot in range(len(arrays)):
        for k, values in enumerate(arrays):
            rows = np.flatnonzero(picks[:, slot] == k)
            if rows.size:
                drawn = rng.integers(0, values.size, size=(rows.size, values.size))
                total[rows] += values[drawn].mean(axis=1)
    return total / len(arrays)


def arm_means(outcomes: Sequence[Sequence[float]], rng: np.random.Generator,
              resamples: int = BOOTSTRAP_RESAMPLES, design: str = "crossed") -> np.ndarray:
    """Bootstrap replicates (resamples,) of one arm's mean, crossed or nested."""
    if design not in DESIGNS:
        raise ValueError(f"design must be one of {DESIGNS}, got {design!r}")
    arrays = _checked(outcomes, "arm_means")
    picks = seed_picks(len(arrays), rng, resamples)
    if design == "nested":
        return nested_means(arrays, rng, picks)
    return crossed_means(arrays, course_counts(arrays[0].size, rng, resamples), picks)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval."""

    mean: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "low": self.low, "high": self.high}


def _percentiles(replicates: np.ndarray) -> tuple[float, float]:
    tail = (1 - CONFIDENCE) / 2 * 100
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return float(low), float(high)


def arm_interval(outcomes: Sequence[Sequence[float]], rng: np.random.Generator,
                 resamples: int = BOOTSTRAP_RESAMPLES, design: str = "crossed") -> Interval:
    """The arm's mean with its percentile interval from ``arm_means``."""
    arrays = _checked(outcomes, "arm_interval")
    low, high = _percentiles(arm_means(arrays, rng, resamples, design))
    return Interval(float(np.mean([a.mean() for a in arrays])), low, high)


@dataclass(frozen=True)
class Comparison:
    """Arm a against arm b on one metric.

    Attributes:
        difference: mean(a) - mean(b), each the mean over seeds of the course means.
        interval: the bootstrap's interval of the difference.
        bootstrap_p: the share of bootstrap differences on the wrong side of zero for
            ``alternative`` ("greater": <= 0, "less": >= 0; two-sided: twice the smaller
            share, at most 1); None with fewer than 2 seeds in an arm, where the seeds'
            spread is unseen and the courses' alone would be taken for the arms'.
        t_test: "Welch" (independent runs) or "paired" (rows of the same runs).
        t_statistic, t_p: that t-test on the seed means (``alternative``), None with
            fewer than 2 seeds in an arm or no spread.
        alternative: "greater" (a > b), "less" (a < b) or "two-sided".
        seeds: (seeds of a, seeds of b).
    """

    difference: float
    interval: Interval
    bootstrap_p: float | None
    t_test: str
    t_statistic: float | None
    t_p: float | None
    alternative: str
    seeds: tuple[int, int]

    def as_dict(self) -> dict:
        return {"difference": self.difference, "interval": self.interval.as_dict(),
                "bootstrap_p": self.bootstrap_p, "t_test": self.t_test,
                "t_statistic": self.t_statistic, "t_p": self.t_p,
                "alternative": self.alternative, "seeds": list(self.seeds)}


def _bootstrap_p(diffs: np.ndarray, alternative: str) -> float:
    below, above = float(np.mean(diffs <= 0)), float(np.mean(diffs >= 0))
    if alternative == "greater":
        return below
    if alternative == "less":
        return above
    return min(1.0, 2 * min(below, above))


def compare(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]],
            rng: np.random.Generator, alternative: str = "two-sided",
            resamples: int = BOOTSTRAP_RESAMPLES, design: str = "crossed",
            paired: bool = False) -> Comparison:
    """Arm ``a`` against arm ``b``: the difference of means, its bootstrap interval and
    p, and a t-test on the seed means. ``design`` "crossed": a and b walked the same
    courses in the same order (one course draw serves both); "nested": their values are
    not shared (each seed's resampled on its own). ``paired``: a and b are rows of the same
    runs, seed k of one being seed k of the other (one seed draw serves both, paired t)."""
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    if design not in DESIGNS:
        raise ValueError(f"design must be one of {DESIGNS}, got {design!r}")
    a_arrays, b_arrays = _checked(a, "compare (a)"), _checked(b, "compare (b)")
    if paired and len(a_arrays) != len(b_arrays):
        raise ValueError(f"compare: paired rows need the same runs; got {len(a_arrays)} "
                         f"and {len(b_arrays)} seeds")
    a_picks = seed_picks(len(a_arrays), rng, resamples)
    b_picks = a_picks if paired else seed_picks(len(b_arrays), rng, resamples)
    if design == "crossed":
        sizes = {x.size for x in a_arrays + b_arrays}
        if len(sizes) != 1:
            raise ValueError(f"compare: a crossed design needs the same courses for every "
                             f"seed of both arms; got course counts {sorted(sizes)}")
        counts = course_counts(sizes.pop(), rng, resamples)
        diffs = crossed_means(a_arrays, counts, a_picks) - crossed_means(b_arrays, counts,
                                                                         b_picks)
    else:
        diffs = nested_means(a_arrays, rng, a_picks) - nested_means(b_arrays, rng, b_picks)
    a_means = np.array([x.mean() for x in a_arrays])
    b_means = np.array([x.mean() for x in b_arrays])
    difference = float(a_means.mean() - b_means.mean())
    low, high = _percentiles(diffs)
    enough = min(a_means.size, b_means.size) >= 2
    t_statistic = t_p = None
    # (Rounding leaves a spread of 1e-17 where the seeds agree: a t of 1e16 says nothing.)
    spread = ((a_means - b_means).std() > 1e-12 if paired
              else a_means.std() > 1e-12 or b_means.std() > 1e-12)
    if enough and spread:
        test = (stats.ttest_rel(a_means, b_means, alternative=alternative) if paired else
                stats.ttest_ind(a_means, b_means, equal_var=False, alternative=alternative))
        t_statistic, t_p = float(test.statistic), float(test.pvalue)
    return Comparison(difference, Interval(difference, low, high),
                      _bootstrap_p(diffs, alternative) if enough else None,
                      "paired" if paired else "Welch", t_statistic, t_p, alternative,
                      (a_means.size, b_means.size))


def level_reached(success: dict[int, Sequence[float]], threshold: float = 0.5,
                  resamples: int = 5000, seed: int = 0) -> tuple[int, int, int]:
    """The terrain level reached: the highest level whose mean success over its courses is
    at least ``threshold`` (-1 where none is), with a 95 % percentile bootstrap interval
    (each level's courses resampled with replacement, ``resamples`` times, seeded).

    ``success``: per level (an int of ``quadenv.ladder``), the per-course outcomes in
    [0, 1]; every level needs at least one course. Returns (level, low, high)."""
    if not success:
        raise ValueError("level_reached needs the success of at least one level")
    levels = sorted(success)
    outcomes = [np.asarray(success[k], dtype=float) for k in levels]
    for k, values in zip(levels, outcomes, strict=True):
        if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
            raise ValueError(f"level {k}: the courses' outcomes must be a non-empty list of "
                             f"finite values, got {success[k]!r}")

    def reached(means: np.ndarray) -> np.ndarray:  # (..., levels) -> (...)
        return reached_levels(means, levels, threshold)

    point = int(reached(np.array([values.mean() for values in outcomes])))
    rng = np.random.default_rng(seed)
    boot = np.stack([values[rng.integers(0, values.size, (resamples, values.size))].mean(1)
                     for values in outcomes], axis=-1)
    low, high = np.percentile(reached(boot), [2.5, 97.5])
    return point, int(np.floor(low)), int(np.ceil(high))


def reached_levels(means: np.ndarray, levels: Sequence[int], threshold: float = 0.5
                   ) -> np.ndarray:
    """(..., len(levels)) mean successes, one per level of ``levels`` (ascending) -> (...)
    the level reached: the highest level with mean success >= ``threshold``, -1 where none."""
    passed = np.asarray(means) >= threshold
    index = np.where(passed, np.arange(len(levels)), -1).max(axis=-1)
    return np.where(index >= 0, np.asarray(levels)[np.maximum(index, 0)], -1)


# ---------------------------------------------------------------- levels reached over seeds
# A ladder study's arm is ``seeds`` runs, each scored on the same courses at every level: an
# outcome is a list (one entry per seed) of (levels, courses) arrays. A run's metric is its
# level reached (``reached_levels`` of its per-level means); an arm's, the mean over seeds.
# The bootstrap is crossed as above: a replicate draws the seeds and, per level, one multiset
# of courses that every drawn seed of every row walks. The tests see only the runs' levels.

EXACT_LIMIT = 200_000  # at most this many arrangements are enumerated; beyond, drawn
RANDOM_ARRANGEMENTS = 100_000


def _level_arrays(outcomes: Sequence[np.ndarray], name: str) -> list[np.ndarray]:
    arrays = [np.asarray(o, dtype=float) for o in outcomes]
    if not arrays or any(a.ndim != 2 or a.size == 0 for a in arrays):
        raise ValueError(f"{name}: need at least one seed, each a (levels, courses) array")
    if len({a.shape for a in arrays}) != 1:
        raise ValueError(f"{name}: every seed needs the same levels and courses; got "
                         f"{sorted({a.shape for a in arrays})}")
    if any(not np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{name}: outcomes must be finite")
    return arrays


def run_levels(outcomes: Sequence[np.ndarray], levels: Sequence[int],
               threshold: float = 0.5) -> np.ndarray:
    """Each run's level reached (ints), from its (levels, courses) outcomes."""
    arrays = _level_arrays(outcomes, "run_levels")
    return reached_levels(np.stack(arrays).mean(axis=2), levels, threshold).astype(int)


def level_counts(n_levels: int, n_courses: int, rng: np.random.Generator,
                 resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """(resamples, n_levels, n_courses): how often each course of each level is drawn."""
    return rng.multinomial(n_courses, np.full(n_courses, 1.0 / n_courses),
                           size=(resamples, n_levels))


def level_means(outcomes: Sequence[np.ndarray], levels: Sequence[int], counts: np.ndarray,
                picks: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Replicates (resamples,) of the arm's mean level reached: each replicate's courses
    (``level_counts``) and seeds (``seed_picks``)."""
    arrays = np.stack(_level_arrays(outcomes, "level_means"))  # (seeds, levels, courses)
    if counts.shape[1:] != arrays.shape[1:]:
        raise ValueError(f"level_means: counts {counts.shape} do not fit {arrays.shape}")
    means = np.einsum("rlc,nlc->rnl", counts, arrays) / arrays.shape[2]
    reached = reached_levels(means, levels, threshold)  # (resamples, seeds)
    return np.take_along_axis(reached, picks, axis=1).mean(axis=1)


def level_interval(outcomes: Sequence[np.ndarray], levels: Sequence[int],
                   rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
                   threshold: float = 0.5) -> Interval:
    """The arm's mean level reached with its crossed bootstrap interval."""
    arrays = _level_arrays(outcomes, "level_interval")
    counts = level_counts(arrays[0].shape[0], arrays[0].shape[1], rng, resamples)
    reps = level_means(arrays, levels, counts, seed_picks(len(arrays), rng, resamples),
                       threshold)
    low, high = _percentiles(reps)
    return Interval(float(run_levels(arrays, levels, threshold).mean()), low, high)


def _p_of(null: np.ndarray, observed: float, alternative: str) -> float:
    """The share of a null distribution at or beyond ``observed`` (two-sided: twice the
    smaller tail, at most 1), with a tolerance for the means' rounding."""
    tol = 1e-9 * max(1.0, abs(observed))
    greater, less = float(np.mean(null >= observed - tol)), float(np.mean(null <= observed + tol))
    return {"greater": greater, "less": less}.get(alternative, min(1.0, 2 * min(greater, less)))


def sign_flip_p(differences: Sequence[float], alternative: str = "two-sided",
                rng: np.random.Generator | None = None) -> float:
    """The sign-flip (one-sample permutation) test of mean(differences) against 0: exact
    over every sign pattern (up to ``EXACT_LIMIT``), else over ``RANDOM_ARRANGEMENTS``
    drawn from ``rng``."""
    d = np.asarray(differences, dtype=float)
    if alternative not in ALTERNATIVES or d.ndim != 1 or d.size == 0:
        raise ValueError("sign_flip_p needs a non-empty 1-D array and an alternative of "
                         f"{ALTERNATIVES}")
    if 2 ** d.size <= EXACT_LIMIT:
        signs = 1 - 2 * ((np.arange(2 ** d.size)[:, None] >> np.arange(d.size)) & 1)
    else:
        signs = (rng or np.random.default_rng(0)).choice([-1, 1], (RANDOM_ARRANGEMENTS, d.size))
    return _p_of((signs * d).mean(axis=1), float(d.mean()), alternative)


def permutation_p(a: Sequence[float], b: Sequence[float], alternative: str = "two-sided",
                  rng: np.random.Generator | None = None) -> float:
    """The permutation test of mean(a) - mean(b) for independent samples: exact over every
    split of the pooled values into groups of len(a) and len(b) (up to ``EXACT_LIMIT``),
    else over ``RANDOM_ARRANGEMENTS`` drawn from ``rng``."""
    from itertools import combinations
    from math import comb

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if alternative not in ALTERNATIVES or a.ndim != 1 or b.ndim != 1 or not (a.size and b.size):
        raise ValueError("permutation_p needs two non-empty 1-D arrays and an alternative "
                         f"of {ALTERNATIVES}")
    pooled, n = np.concatenate([a, b]), a.size
    if comb(pooled.size, n) <= EXACT_LIMIT:
        groups = np.zeros((comb(pooled.size, n), pooled.size), dtype=bool)
        for row, chosen in enumerate(combinations(range(pooled.size), n)):
            groups[row, list(chosen)] = True
    else:
        generator = rng or np.random.default_rng(0)
        order = np.argsort(generator.random((RANDOM_ARRANGEMENTS, pooled.size)), axis=1)
        groups = order < n
    null = (groups @ pooled) / n - (~groups @ pooled) / b.size
    return _p_of(null, float(a.mean() - b.mean()), alternative)


@dataclass(frozen=True)
class LevelComparison:
    """Arm a against row b in level reached.

    Attributes:
        difference: mean level reached of a minus b's.
        interval: the crossed bootstrap's interval of the difference.
        bootstrap_p: its share of replicates on the wrong side of zero (as ``Comparison``'s).
        test: "permutation" (independent runs: exact over the splits of the seeds),
            "sign-flip, paired" (rows of the same runs: the per-run differences) or
            "sign-flip, against a baseline" (a's levels minus b's one level).
        p: that test's p (``alternative``).
        welch_p: Welch's t-test on the levels, independent runs only (a check), None with
            fewer than 2 seeds a side or no spread.
        levels_a, levels_b: the runs' levels reached.
    """

    difference: float
    interval: Interval
    bootstrap_p: float
    test: str
    p: float
    welch_p: float | None
    alternative: str
    levels_a: tuple[int, ...]
    levels_b: tuple[int, ...]

    def as_dict(self) -> dict:
        return {"difference": self.difference, "interval": self.interval.as_dict(),
                "bootstrap_p": self.bootstrap_p, "test": self.test, "p": self.p,
                "welch_p": self.welch_p, "alternative": self.alternative,
                "levels_a": list(self.levels_a), "levels_b": list(self.levels_b)}


def compare_levels(a: Sequence[np.ndarray], b: Sequence[np.ndarray], levels: Sequence[int],
                   rng: np.random.Generator, alternative: str = "two-sided",
                   paired: bool = False, baseline: bool = False,
                   resamples: int = BOOTSTRAP_RESAMPLES, threshold: float = 0.5
                   ) -> LevelComparison:
    """Arm ``a`` against row ``b`` in level reached, both (levels, courses) outcomes per
    seed on the same courses. ``paired``: rows of the same runs; ``baseline``: b is one
    controller without seeds (a baseline: its one row serves every replicate)."""
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    a_arrays = _level_arrays(a, "compare_levels (a)")
    b_arrays = _level_arrays(b, "compare_levels (b)")
    if a_arrays[0].shape != b_arrays[0].shape:
        raise ValueError("compare_levels: a and b need the same levels and courses")
    if paired and len(a_arrays) != len(b_arrays):
        raise ValueError("compare_levels: paired rows need the same runs")
    if baseline and len(b_arrays) != 1:
        raise ValueError("compare_levels: a baseline is one row")
    counts = level_counts(*a_arrays[0].shape, rng, resamples)
    a_picks = seed_picks(len(a_arrays), rng, resamples)
    b_picks = (a_picks if paired else np.zeros((resamples, 1), dtype=int) if baseline
               else seed_picks(len(b_arrays), rng, resamples))
    diffs = (level_means(a_arrays, levels, counts, a_picks, threshold)
             - level_means(b_arrays, levels, counts, b_picks, threshold))
    la, lb = run_levels(a_arrays, levels, threshold), run_levels(b_arrays, levels, threshold)
    difference = float(la.mean() - lb.mean())
    welch = None
    if paired:
        test, p = "sign-flip, paired", sign_flip_p(la - lb, alternative, rng)
    elif baseline:
        test, p = "sign-flip, against a baseline", sign_flip_p(la - lb[0], alternative, rng)
    else:
        test, p = "permutation", permutation_p(la, lb, alternative, rng)
        if min(la.size, lb.size) >= 2 and (la.std() > 0 or lb.std() > 0):
            welch = float(stats.ttest_ind(la, lb, equal_var=False,
                                          alternative=alternative).pvalue)
    low, high = _percentiles(diffs)
    return LevelComparison(difference, Interval(difference, low, high),
                           _bootstrap_p(diffs, alternative), test, p, welch, alternative,
                           tuple(int(x) for x in la), tuple(int(x) for x in lb))
