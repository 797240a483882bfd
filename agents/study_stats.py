"""The study's statistics: intervals and tests over seeds and courses.

A study arm is ``seeds`` runs, each scored on the same test courses, so an outcome is a
list (one entry per seed) of arrays (one value per course, e.g. 1.0 for a success). Two
sources of spread: the seed (training luck) and the course (terrain luck). The bootstrap
resamples both, seeds first and then courses within each drawn seed; the Welch test sees
only the seed means, which is what a study with few seeds can honestly claim.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_RESAMPLES = 10_000
CONFIDENCE = 0.95


def _checked(outcomes: Sequence[Sequence[float]], name: str) -> list[np.ndarray]:
    arrays = [np.asarray(o, dtype=float) for o in outcomes]
    if not arrays or any(a.ndim != 1 or a.size == 0 for a in arrays):
        raise ValueError(f"{name}: need at least one seed, each with a 1-D array of at least "
                         "one course outcome")
    if any(not np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{name}: outcomes must be finite")
    return arrays


def hierarchical_means(outcomes: Sequence[Sequence[float]], rng: np.random.Generator,
                       resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """Bootstrap replicates (resamples,) of the arm's mean (the mean over seeds of each
    seed's mean over courses): seeds drawn with replacement, then each drawn seed's
    courses drawn with replacement."""
    arrays = _checked(outcomes, "hierarchical_means")
    n_seeds = len(arrays)
    picks = rng.integers(0, n_seeds, size=(resamples, n_seeds))
    # Each seed's course resamples once, (resamples, n_seeds) means of seed k's courses.
    course_means = np.stack([a[rng.integers(0, a.size, size=(resamples, a.size))].mean(axis=1)
                             for a in arrays], axis=1)
    # Resample r uses seed picks[r, j] with that seed's r-th course resample.
    drawn = np.take_along_axis(course_means, picks, axis=1)
    return drawn.mean(axis=1)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval."""

    mean: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "low": self.low, "high": self.high}


def arm_interval(outcomes: Sequence[Sequence[float]], rng: np.random.Generator,
                 resamples: int = BOOTSTRAP_RESAMPLES) -> Interval:
    """The arm's mean with its percentile interval from ``hierarchical_means``."""
    arrays = _checked(outcomes, "arm_interval")
    replicates = hierarchical_means(arrays, rng, resamples)
    tail = (1 - CONFIDENCE) / 2 * 100
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return Interval(float(np.mean([a.mean() for a in arrays])), float(low), float(high))


@dataclass(frozen=True)
class Comparison:
    """Arm a against arm b on one metric.

    Attributes:
        difference: mean(a) - mean(b), each the mean over seeds of the course means.
        interval: the hierarchical bootstrap's interval of the difference.
        bootstrap_p: one-sided, the share of bootstrap differences <= 0 (for a > b).
        welch_t, welch_p: Welch's t-test on the seed means (``alternative``), None with
            fewer than 2 seeds in an arm or no spread in either.
        alternative: "greater" (a > b) or "two-sided".
        seeds: (seeds of a, seeds of b).
    """

    difference: float
    interval: Interval
    bootstrap_p: float
    welch_t: float | None
    welch_p: float | None
    alternative: str
    seeds: tuple[int, int]

    def as_dict(self) -> dict:
        return {"difference": self.difference, "interval": self.interval.as_dict(),
                "bootstrap_p_greater": self.bootstrap_p, "welch_t": self.welch_t,
                "welch_p": self.welch_p, "alternative": self.alternative,
                "seeds": list(self.seeds)}


def compare(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]],
            rng: np.random.Generator, alternative: str = "two-sided",
            resamples: int = BOOTSTRAP_RESAMPLES) -> Comparison:
    """Arm ``a`` against arm ``b``: the difference of means, its bootstrap interval and
    one-sided bootstrap p, and Welch's test on the seed means."""
    if alternative not in ("greater", "two-sided"):
        raise ValueError(f"alternative must be 'greater' or 'two-sided', got {alternative!r}")
    a_arrays, b_arrays = _checked(a, "compare (a)"), _checked(b, "compare (b)")
    diffs = (hierarchical_means(a_arrays, rng, resamples)
             - hierarchical_means(b_arrays, rng, resamples))
    a_means = np.array([x.mean() for x in a_arrays])
    b_means = np.array([x.mean() for x in b_arrays])
    difference = float(a_means.mean() - b_means.mean())
    tail = (1 - CONFIDENCE) / 2 * 100
    low, high = np.percentile(diffs, [tail, 100 - tail])
    welch_t = welch_p = None
    spread = a_means.std() > 0 or b_means.std() > 0
    if min(a_means.size, b_means.size) >= 2 and spread:
        test = stats.ttest_ind(a_means, b_means, equal_var=False, alternative=alternative)
        welch_t, welch_p = float(test.statistic), float(test.pvalue)
    return Comparison(difference, Interval(difference, float(low), float(high)),
                      float(np.mean(diffs <= 0)), welch_t, welch_p, alternative,
                      (a_means.size, b_means.size))
