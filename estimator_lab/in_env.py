"""Judge the impact estimator where it is used: in the walking env, under the actions a policy
can take, on every terrain (issue 11, item 4).

    quadimpact-evaluate-in-env [--steps 200] [--episodes 3] [--terrains ...] [--out results/in_env]
                               [--encoder-bits 12] [--control-hz 500]
    quadimpact-evaluate-in-env --rates 500 1000 [--out results/control_rate] [--grid-out DIR]
    quadimpact-evaluate-in-env --estimator momentum-observer --compare ann-ukf oracle

Rate: every env and detector runs at ``--control-hz`` (default ``quadenv.rates.
CONTROL_RATE_HZ``, 500 Hz; 1000 gives the grid of before the switch), with the shipped
calibrations of that rate (``estimator.pipeline.calibration_path``) and ``dt = 1 /
control_hz``; an env step is the env's default at that rate (12 ticks = 24 ms at 500 Hz, 25
ticks = 25 ms at 1 kHz). The windows below are times, converted to ticks at the rate
(``ms_to_ticks``, rounded up), and delays are in ms of the rate's ticks. ``--rates A B ...``
runs the grid at each rate in one run, on the same seeds, writes each rate's grid to
``<out>/<rate>hz/`` and a side-by-side table of the env's estimator to ``<out>/results.md``
(the first rate against each other; ``--grid-out DIR`` writes the default rate's grid to DIR
too, as a single-rate run would).

Grid: each terrain (an env ID, QuadImpact-v0's family by default; the event env's family,
``QuadImpactEvents*-v0``, on its ``estimated`` arm, may be given too) x action group

* ``zero``: the nominal trot;
* ``random``: uniform in the action box, a fresh draw every env step (41.7 Hz at 500 Hz,
  40 Hz at 1 kHz), from
  ``numpy.random.default_rng([RANDOM_ACTION_SALT, seed])`` for the episode's course seed;
* ``const(c,s,t)``: the 27 constant actions with clearance c, step length s and touchdown
  offset t each at -1 / 0 / +1, the same for all four legs (``const(0,0,0)`` is ``zero``;
  on the event env its reflex entries stay 0);
* ``policy``: the shipped policy (``agents/pretrained``), deterministic, on the terrain's env
  of the policy's own family (an event-env policy runs on ``QuadImpactEvents*-v0``).

Episodes: course seeds ``agents.rollout.TEST_SEED_BASE + i`` (the held-out test courses of
``quadimpact-evaluate``), i < ``--episodes``, difficulty 1, the ``estimated`` arm (the
shipped policy's), the env's default sensors (``quadenv.sensors.SensorParams``); with
``--encoder-bits N`` the motor encoders have N bits instead (the robustness row). Each
episode runs ``--steps`` env steps (the env's default step at the rate) or until it
terminates (fall or
finish), whichever is first; the 0.2 s settle block of ``reset`` is not scored. Swing is the
gait's command (the env's ``last_swing``): on QuadImpact-v0 its clock's, on the event env
what it ran, since its contact events end swings early. Every
episode of a cell uses the same courses, so cells differ only by action.

Ground truth per (tick, leg), both ways: ``foot`` = PyBullet's normal force on the foot link
after the tick >= 1 N (the env's ``true_contact_ticks``); ``leg`` = the normal force on any
link of the leg (thigh, shank, foot) >= 1 N (``TrackRecord.leg_normal``). The estimate of tick
k (from the encoders and the current of tick k) is compared with the contact after tick k, as
the env's ``info`` does.

Metrics (per leg and pooled over the legs; every episode scored separately, then pooled):

* contact F1 = 2 TP / (2 TP + FP + FN) and agreement = share of (tick, leg) where the flag
  equals the truth;
* free swing ticks flagged: the share of *truly free* swing ticks that are flagged. A tick is
  truly free when the gait commands swing for that leg and the truth (foot, or any link of the
  leg, per the column) shows no contact at any tick within +-``FREE_MARGIN_MS`` (15 ms: 15
  ticks at 1 kHz, 8 at 500 Hz), the window clipped to the episode's scored ticks;
* touchdown delay: a contact event is a maximal run of true-contact ticks of one leg; events
  already under way at the episode's first scored tick are skipped (no touchdown seen). The
  delay is the first flagged tick inside the event minus its first tick, in ms (a flag that is
  already up at the first tick counts 0). An event with no flag inside it is a *miss*: misses
  are reported as a share of the events and left out of the median and p95; the true normal
  force at that first flagged tick is the force at detection (median over the touchdowns);
* force: per contact event of >= ``MIN_EVENT_MS`` (20 ms: 20 ticks at 1 kHz, 10 at 500 Hz),
  the Spearman rank correlation
  of the estimate's |F| with the true normal force (foot, or whole leg) over the event; the
  median over those events, beside the pooled Spearman over all their ticks. An event where
  the estimate is constant (e.g. never above the dead band) has no ranking information and
  counts as 0; where the truth is constant it is skipped.

Detectors, all given the same inputs (the encoders, the measured currents and the IMU of
the run), each a registered estimator (``estimator.registry``) behind the protocol
(``estimator.protocol``), reset at the settle block's first tick and run over the episode:

* ``estimator``: the env's own (``--estimator``, default the env's: ``momentum-hybrid``),
  read from ``env.unwrapped.last_block``;
* ``fixed``: ``ann-ukf`` with the fixed threshold instead, at the same quantile of the same
  no-load data (the calibration's ``fixed_threshold``): what the state-dependent rule gains;
* ``hung``: ``ann-ukf`` with the ``extended`` ANN learned on the hung robot alone, with its
  calibration (the paper's method without the moving body);
* ``raw``: ``raw-residual``, the body ANN's |T_m - T_p| against the calibration's raw
  threshold, no filter (as ``quadimpact-report``);
* ``model_based``: ``inverse-dynamics``, PyBullet's exact inverse dynamics of the
  *fixed-base* robot + the motor friction, with the filter the report calibrated for it
  (shipped per rate; left out, with a note, at a rate without one). On the walking robot it
  is the leg's own rigid-body model with the body's acceleration and rotation missing, so
  the torque that moving the body puts on a swinging leg reads as an impact;
* each name of ``--compare`` (default ``momentum-hybrid``, ``momentum-observer``,
  ``ann-ukf`` and ``oracle``, PyBullet's own contact: the upper bound, less the env's
  own), under its name.

Targets (issue 11): F1 >= 0.95 and at most 2 % of free swing ticks flagged, per cell.
Writes ``results.json`` (every cell, per leg) and ``results.md`` (tables) to ``--out``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agents.rollout import SPAWN, TEST_SEED_BASE
from estimator.fileio import write_results
from estimator.protocol import RobotDescription, SensorBlock
from estimator.registry import (
    DEFAULT_ESTIMATOR,
    MODEL_BASED_ESTIMATOR,
    PAPER_ESTIMATOR,
    estimator_names,
    make_estimator,
)
from quadenv.rates import CONTROL_RATE_HZ, LEGACY_CONTROL_HZ
from quadenv.task import CONTACT_THRESHOLD

# The windows are times, converted to ticks at the grid's rate (``ms_to_ticks``).
FREE_MARGIN_MS = 15.0  # either side of a truly free swing tick without any true contact
MIN_EVENT_MS = 20.0  # shortest contact event for the per-contact Spearman
FREE_MARGIN = 15  # ticks at 1 kHz: the pure functions' default (``free_swing``, ...)
MIN_EVENT_TICKS = 20  # ticks at 1 kHz
DT_MS = 1.0  # one control tick at 1 kHz (``touchdown_delays``' default)
RANDOM_ACTION_SALT = 11_004  # with the course seed, seeds the uniform random actions
TARGET_F1 = 0.95
TARGET_FREE_FLAGGED = 0.02
DEFAULT_STEPS = 200
DEFAULT_EPISODES = 3
LEGS = ("FL", "FR", "HL", "HR")
TRUTHS = ("foot", "leg")
HUNG_MODEL = "extended"
# The baselines re-run on every episode's readings: label -> (registered estimator, options).
BASELINES: dict[str, tuple[str, dict]] = {
    "fixed": ("ann-ukf", {"threshold": "fixed"}),
    "hung": ("ann-ukf", {"model": HUNG_MODEL}),
    "raw": ("raw-residual", {}),
    "model_based": ("inverse-dynamics", {}),
}
# Other registered estimators re-run the same way by default (``--compare``), by name:
# these, less the env's own (``default_compare``).
COMPARED = (DEFAULT_ESTIMATOR, MODEL_BASED_ESTIMATOR, PAPER_ESTIMATOR, "oracle")
ESTIMATOR_TITLES = {
    "ann-ukf": "ann-ukf, the paper's method: the body ANN with the IMU + calibrated filter "
               "and state-dependent threshold",
    "momentum-observer": "momentum-observer: the generalized-momentum observer of each leg "
                         "on the moving base",
    "momentum-hybrid": "momentum-hybrid: the momentum observer plus a network for what its "
                       "rigid-body model lacks",
    "oracle": "oracle: PyBullet's contact on any link of the leg (the upper bound)",
}


def default_compare(estimator: str) -> tuple[str, ...]:
    """The estimators compared by default with the env's own ``estimator``."""
    return tuple(name for name in COMPARED if name != estimator)


DEFAULT_COMPARE = default_compare(DEFAULT_ESTIMATOR)
DETECTORS = ("estimator", *BASELINES)  # the fixed labels; compared names follow them
CONSTANT_ACTIONS = tuple(itertools.product((-1, 0, 1), repeat=3))
GROUP_KINDS = ("zero", "random", "constants", "policy")


# ---------------------------------------------------------------------- pure metrics


def tick_ms(control_hz: float) -> float:
    """One control tick at ``control_hz``, in ms: 1 at 1 kHz, 2 at 500 Hz."""
    return 1000.0 / control_hz


def ms_to_ticks(ms: float, control_hz: float) -> int:
    """A window of ``ms`` in whole ticks at ``control_hz``, rounded up (the window covers at
    least that time) and at least 1: 15 ms is 15 ticks at 1 kHz and 8 (16 ms) at 500 Hz,
    20 ms is 20 and 10."""
    return max(1, math.ceil(ms * control_hz / 1000.0 - 1e-9))



def confusion(flag: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Counts (TP, FP, FN, TN) per leg of (T, L) bool arrays -> (L, 4) int."""
    flag, truth = np.asarray(flag, bool), np.asarray(truth, bool)
    return np.stack([np.sum(flag & truth, 0), np.sum(flag & ~truth, 0),
                     np.sum(~flag & truth, 0), np.sum(~flag & ~truth, 0)], axis=-1)


def f1_agreement(counts: np.ndarray) -> tuple[float | None, float | None]:
    """F1 and agreement from (TP, FP, FN, TN); F1 is 1 when neither side has a contact."""
    tp, fp, fn, tn = (int(c) for c in counts)
    total = tp + fp + fn + tn
    if total == 0:
        return None, None
    f1 = 2 * tp / (2 * tp + fp + fn) if 2 * tp + fp + fn else 1.0
    return f1, (tp + tn) / total


def near_contact(truth: np.ndarray, margin: int = FREE_MARGIN) -> np.ndarray:
    """(T, L) bool: some true contact within +-``margin`` ticks (window clipped to [0, T))."""
    truth = np.asarray(truth, bool)
    n = truth.shape[0]
    csum = np.concatenate([np.zeros((1,) + truth.shape[1:], int), np.cumsum(truth, 0)])
    k = np.arange(n)
    lo, hi = np.clip(k - margin, 0, n), np.clip(k + margin + 1, 0, n)
    return (csum[hi] - csum[lo]) > 0


def free_swing(swing: np.ndarray, truth: np.ndarray, margin: int = FREE_MARGIN) -> np.ndarray:
    """Truly free swing ticks (T, L): commanded swing and no true contact within +-margin."""
    return np.asarray(swing, bool) & ~near_contact(truth, margin)


def contact_events(truth: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a (T,) bool array as (start, stop) tick pairs, stop exclusive."""
    t = np.concatenate([[False], np.asarray(truth, bool), [False]])
    edges = np.flatnonzero(t[1:] != t[:-1])
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def touchdown_delays(flag: np.ndarray, truth: np.ndarray, dt_ms: float = DT_MS
                     ) -> tuple[list[float], int]:
    """Delays (ms) of one leg's touchdowns in (T,) arrays of ``dt_ms`` ticks, and the
    number of misses.

    Events under way at tick 0 are skipped; the delay is the first flagged tick in the event
    minus its first tick; an event never flagged is a miss (not in the delays).
    """
    flag = np.asarray(flag, bool)
    delays, misses = [], 0
    for start, stop in contact_events(truth):
        if start == 0:
            continue
        hits = np.flatnonzero(flag[start:stop])
        if hits.size:
            delays.append(float(hits[0]) * dt_ms)
        else:
            misses += 1
    return delays, misses


def _ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks (1-based, ties share their mean rank), as ``scipy.stats.rankdata``."""
    order = np.argsort(x, kind="mergesort")
    inverse = np.empty(x.size, np.intp)
    inverse[order] = np.arange(x.size)
    xs = x[order]
    new = np.concatenate([[True], xs[1:] != xs[:-1]])
    dense = np.cumsum(new)[inverse]
    bounds = np.concatenate([np.flatnonzero(new), [x.size]])
    return 0.5 * (bounds[dense] + bounds[dense - 1] + 1)


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rho (average ranks for ties); None if y is constant, 0 if only x is."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 2 or np.ptp(y) == 0:
        return None
    if np.ptp(x) == 0:
        return 0.0
    rx, ry = _ranks(x), _ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    return float(np.dot(rx, ry) / np.sqrt(np.dot(rx, rx) * np.dot(ry, ry)))


def per_contact_spearman(estimate: np.ndarray, true_force: np.ndarray, truth: np.ndarray,
                         min_ticks: int = MIN_EVENT_TICKS
                         ) -> tuple[list[float], np.ndarray, np.ndarray]:
    """One leg's (T,) arrays: the Spearman of each contact event of >= ``min_ticks`` ticks,
    and the (estimate, truth) samples of those events for the pooled figure."""
    rhos, xs, ys = [], [], []
    for start, stop in contact_events(truth):
        if stop - start < min_ticks:
            continue
        x, y = estimate[start:stop], true_force[start:stop]
        xs.append(x)
        ys.append(y)
        rho = spearman(x, y)
        if rho is not None:
            rhos.append(rho)
    empty = np.zeros(0)
    return rhos, np.concatenate(xs) if xs else empty, np.concatenate(ys) if ys else empty


def detection_forces(flag: np.ndarray, truth: np.ndarray, true_force: np.ndarray
                     ) -> list[float]:
    """One leg's (T,) arrays: the true normal force (N) at the first flagged tick of each
    touchdown ``touchdown_delays`` times (events under way at tick 0 and misses left out)."""
    flag = np.asarray(flag, bool)
    out = []
    for start, stop in contact_events(truth):
        if start == 0:
            continue
        hits = np.flatnonzero(flag[start:stop])
        if hits.size:
            out.append(float(true_force[start + hits[0]]))
    return out


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


# ---------------------------------------------------------------------- accumulation


class Tally:
    """Running sums of one (detector, truth) pair over episodes, per leg, at ``control_hz``:
    the free-swing margin and the shortest event for the Spearman are ``FREE_MARGIN_MS`` and
    ``MIN_EVENT_MS`` in ticks at that rate, the delays in ms of its ticks."""

    def __init__(self, control_hz: float = CONTROL_RATE_HZ) -> None:
        self.control_hz = float(control_hz)
        self.margin = ms_to_ticks(FREE_MARGIN_MS, control_hz)
        self.min_event = ms_to_ticks(MIN_EVENT_MS, control_hz)
        self.tick_ms = tick_ms(control_hz)
        self.counts = np.zeros((4, 4), np.int64)
        self.free = np.zeros(4, np.int64)
        self.free_flagged = np.zeros(4, np.int64)
        self.delays: list[list[float]] = [[] for _ in LEGS]
        self.detect_force: list[list[float]] = [[] for _ in LEGS]
        self.misses = np.zeros(4, np.int64)
        self.rhos: list[list[float]] = [[] for _ in LEGS]
        self.samples: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in LEGS]

    def add(self, flag: np.ndarray, force: np.ndarray, truth_force: np.ndarray,
            swing: np.ndarray) -> None:
        """One episode's (T, 4) flag, estimated |F| (N), true normal force (N), swing."""
        truth = truth_force >= CONTACT_THRESHOLD
        self.counts += confusion(flag, truth)
        free = free_swing(swing, truth, self.margin)
        self.free += free.sum(0)
        self.free_flagged += (free & flag).sum(0)
        for leg in range(4):
            delays, misses = touchdown_delays(flag[:, leg], truth[:, leg], self.tick_ms)
            self.delays[leg] += delays
            self.misses[leg] += misses
            self.detect_force[leg] += detection_forces(flag[:, leg], truth[:, leg],
                                                       truth_force[:, leg])
            rhos, x, y = per_contact_spearman(force[:, leg], truth_force[:, leg], truth[:, leg],
                                              self.min_event)
            self.rhos[leg] += rhos
            self.samples[leg].append((x, y))

    def summary(self, legs: list[int]) -> dict:
        f1, agreement = f1_agreement(self.counts[legs].sum(0))
        free, flagged = int(self.free[legs].sum()), int(self.free_flagged[legs].sum())
        delays = [d for i in legs for d in self.delays[i]]
        misses = int(self.misses[legs].sum())
        at_detection = [f for i in legs for f in self.detect_force[i]]
        rhos = [r for i in legs for r in self.rhos[i]]
        x = np.concatenate([s[0] for i in legs for s in self.samples[i]] or [np.zeros(0)])
        y = np.concatenate([s[1] for i in legs for s in self.samples[i]] or [np.zeros(0)])
        n_events = len(delays) + misses
        return {
            "f1": f1, "agreement": agreement,
            "confusion": [int(c) for c in self.counts[legs].sum(0)],  # TP, FP, FN, TN
            "free_swing_ticks": free, "free_flagged_ticks": flagged,
            "free_flagged_share": flagged / free if free else None,
            "touchdowns": n_events, "misses": misses,
            "miss_share": misses / n_events if n_events else None,
            "delay_median_ms": _pct(delays, 50), "delay_p95_ms": _pct(delays, 95),
            "force_at_detection_median_n": _pct(at_detection, 50),
            "contact_events_for_force": len(rhos),
            "spearman_per_contact_median": float(np.median(rhos)) if rhos else None,
            "spearman_pooled": spearman(x, y),
            "targets_met": (f1 is not None and f1 >= TARGET_F1 and free > 0
                            and flagged / free <= TARGET_FREE_FLAGGED),
        }

    def report(self) -> dict:
        out = {name: self.summary([i]) for i, name in enumerate(LEGS)}
        out["pooled"] = self.summary(list(range(4)))
        return out


# ---------------------------------------------------------------------- detectors


# ---------------------------------------------------------------------- running a cell

_WORKER: dict = {}  # per-process cache: envs by terrain ID, the policy, the ID model


def _env(env_id: str, encoder_bits: int | None = None,
         base_action: tuple[float, ...] | None = None, control_hz: float = CONTROL_RATE_HZ,
         estimator: str = DEFAULT_ESTIMATOR):
    """The cell's env at ``control_hz`` (its default policy rate there, nearest 40 Hz):
    ``estimator`` (a registered name; the default's calibration at that rate) and the
    env's default sensors (``encoder_bits``: other encoders), the ``estimated`` arm;
    ``base_action``: what its zero action means (the shipped policy's, for its group)."""
    import dataclasses

    import gymnasium as gym

    from quadenv.sensors import SensorParams

    key = (env_id, encoder_bits, base_action, float(control_hz), estimator)
    if key not in _WORKER:
        sensors = SensorParams() if encoder_bits is None else dataclasses.replace(
            SensorParams(), encoder_bits=encoder_bits)
        _WORKER[key] = gym.make(f"quadenv:{env_id}", difficulty=1.0, sensors=sensors,
                                base_action=base_action, channel="estimated",
                                control_hz=float(control_hz), estimator=estimator)
    return _WORKER[key]


def detector_specs(compare: tuple[str, ...] = DEFAULT_COMPARE) -> dict[str, tuple[str, dict]]:
    """The re-run detectors: the baselines' labels, then each compared estimator by name."""
    specs = dict(BASELINES)
    for name in compare:
        if name in specs:
            raise ValueError(f"--compare {name!r}: a baseline's label already")
        specs[name] = (name, {})
    return specs


def _detector(label: str, spec: tuple[str, dict], control_hz: float):
    """The detector ``label`` at ``control_hz`` (``estimator.registry``), or a string saying
    why it is left out (an estimator with no calibration at that rate)."""
    key = ("detector", label, float(control_hz))
    if key not in _WORKER:
        name, options = spec
        try:
            _WORKER[key] = make_estimator(name, control_hz, options or None)
        except FileNotFoundError as error:  # no calibration (or network) at this rate
            _WORKER[key] = f"left out at {control_hz:g} Hz: {error}"
    return _WORKER[key]


def _saved_policy():
    from agents.policy import SavedPolicy, pretrained_dir

    if "policy" not in _WORKER:
        _WORKER["policy"] = SavedPolicy(pretrained_dir())
    return _WORKER["policy"]


def policy_base_action() -> tuple[float, ...] | None:
    """The base action the shipped policy acts around (its run's ``env_kwargs``), or None:
    its actions mean nothing in an env without it. Its other settings (sensors, estimator)
    are not copied: the cells judge the env's default estimator under its actions."""
    base = _saved_policy().config.env_kwargs.get("base_action")
    return None if base is None else tuple(float(v) for v in base)


def _policy(env) -> Callable[[np.ndarray], np.ndarray]:
    key = ("bound", id(env))
    if key not in _WORKER:
        _WORKER[key] = _saved_policy().bind(env)
    return _WORKER[key]


def _actor(group: str, env, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The group's actions on ``env``: the 12 swing entries (4 legs x 3) and, on the event
    env, its 16 reflex entries, which only ``random`` and ``policy`` move from 0."""
    size = env.action_space.shape[0]
    if group == "zero":
        return lambda obs: np.zeros(size)
    if group == "random":
        rng = np.random.default_rng([RANDOM_ACTION_SALT, seed])
        return lambda obs: rng.uniform(-1.0, 1.0, size)
    if group == "policy":
        return _policy(env)
    if group.startswith("const(") and group.endswith(")"):
        value = np.zeros(size)
        value[:12] = np.tile(np.array([float(v) for v in group[6:-1].split(",")]), 4)
        return lambda obs: value
    raise ValueError(f"unknown action group {group!r}")


def constant_name(action: tuple[int, int, int]) -> str:
    return "const({},{},{})".format(*action)


def run_episode(env, group: str, seed: int, steps: int) -> dict[str, np.ndarray]:
    """One scored episode: per-tick arrays of the step ticks (the settle block left out)."""
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    settle, _ = base.last_block
    actor = _actor(group, env, seed)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "q", "dq", "current", "foot", "leg", "swing", "flag", "force")}
    blocks = [settle.sensor_block().ticks(1)]  # what the env's estimator ran, in order
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(actor(obs))
        record, estimate = base.last_block
        q, dq, current = record.estimator_inputs()  # what the env's estimator saw
        for key, value in (("q", q), ("dq", dq),
                           ("current", current), ("foot", record.foot_normal),
                           ("leg", record.leg_normal), ("swing", base.last_swing),
                           ("flag", estimate.detected), ("force", estimate.force_magnitude)):
            parts[key].append(np.asarray(value))
        blocks.append(record.sensor_block())
        if terminated or truncated:
            break
    out = {k: np.concatenate(v) for k, v in parts.items()}
    geometry = base.robot.geometry
    out["first"] = settle.first_sensor_block()
    out["readings"] = SensorBlock.concatenate(blocks)
    out["robot"] = RobotDescription(base.robot.hip_offsets, geometry.link1, geometry.link2)
    return out


def _rerun(estimator, ep: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(flags, |F|) of another estimator (``estimator.protocol``) over an episode's
    readings, reset and run through the settle block like the env's own."""
    estimator.reset(ep["first"], ep["robot"])
    res = estimator.run(ep["readings"])
    return res.detected[-n:], res.force_magnitude[-n:]


def run_cell(env_id: str, group: str, episodes: int, steps: int, first_seed: int,
             encoder_bits: int | None = None, control_hz: float = CONTROL_RATE_HZ,
             estimator: str = DEFAULT_ESTIMATOR,
             compare: tuple[str, ...] = DEFAULT_COMPARE) -> dict:
    """Every detector and truth on ``episodes`` episodes of ``group`` on ``env_id``, the env
    (running ``estimator``) and every detector (the baselines and ``compare``) at
    ``control_hz``. ``left_out``: the detectors with no calibration at the rate, and why."""
    env = _env(env_id, encoder_bits, policy_base_action() if group == "policy" else None,
               control_hz, estimator)
    built = {label: _detector(label, spec, control_hz)
             for label, spec in detector_specs(tuple(compare)).items()}
    detectors = {label: d for label, d in built.items() if not isinstance(d, str)}
    left_out = {label: d for label, d in built.items() if isinstance(d, str)}
    tallies = {(d, t): Tally(control_hz) for d in ("estimator", *detectors) for t in TRUTHS}
    ticks, falls, sim_time = 0, 0, 0.0
    for i in range(episodes):
        start = time.perf_counter()
        ep = run_episode(env, group, first_seed + i, steps)
        sim_time += time.perf_counter() - start
        n = ep["q"].shape[0]
        ticks += n
        falls += n < steps * env.unwrapped.ticks_per_step
        flags = {"estimator": (ep["flag"], ep["force"])}
        flags.update({label: _rerun(d, ep, n) for label, d in detectors.items()})
        for (det, truth), tally in tallies.items():
            flag, force = flags[det]
            tally.add(flag, force, ep[truth], ep["swing"])
    metrics: dict = {det: {} for det in ("estimator", *detectors)}
    for (det, truth), tally in tallies.items():
        report = tally.report()
        # Per leg for the env's own only (the per-leg table's), to keep the grid's file small.
        metrics[det][truth] = report if det == "estimator" else {"pooled": report["pooled"]}
    return {"env_id": env_id, "group": group, "episodes": episodes, "ticks": int(ticks),
            "encoder_bits": encoder_bits, "control_hz": float(control_hz),
            "estimator": estimator, "left_out": left_out,
            "ticks_per_step": int(env.unwrapped.ticks_per_step),
            "ended_early": int(falls), "sim_seconds": sim_time, "metrics": metrics}


def _run_cell_args(args: tuple) -> dict:
    return run_cell(*args)


# ---------------------------------------------------------------------- tables


def _f(value, fmt: str = "{:.3f}") -> str:
    return "-" if value is None else fmt.format(value)


def _share(value) -> str:
    return "-" if value is None else f"{100 * value:.1f} %"


def _mark(ok: bool) -> str:
    return "met" if ok else "missed"


def _pooled(cell: dict, det: str, truth: str) -> dict:
    return cell["metrics"][det][truth]["pooled"]


def constants_summary(cells: list[dict], det: str, truth: str) -> dict:
    """min / median / max over the constant-action cells of one terrain, the worst named
    (lowest F1; ties broken by the larger free-swing share)."""
    rows = [(c["group"], _pooled(c, det, truth)) for c in cells]
    out: dict = {"constants": len(rows)}
    for key in ("f1", "agreement", "free_flagged_share", "delay_median_ms", "delay_p95_ms",
                "miss_share", "spearman_per_contact_median", "spearman_pooled"):
        vals = [m[key] for _, m in rows if m[key] is not None]
        out[key] = ({"min": float(np.min(vals)), "median": float(np.median(vals)),
                     "max": float(np.max(vals))} if vals else None)
    worst = min(rows, key=lambda r: ((r[1]["f1"] if r[1]["f1"] is not None else -1.0),
                                     -(r[1]["free_flagged_share"] or 0.0)))
    out["worst"] = worst[0]
    out["targets_met"] = sum(m["targets_met"] for _, m in rows)
    return out


def _mmm(summary: dict, key: str, share: bool = False) -> str:
    s = summary[key]
    if s is None:
        return "-"
    fmt = _share if share else (lambda v: _f(v, "{:.2f}"))
    return f"{fmt(s['median'])} ({fmt(s['min'])}–{fmt(s['max'])})"


def markdown_table(results: dict, det: str = "estimator") -> str:
    """Rows: terrain x action group; the constants as min / median / max."""
    head = ("| terrain | actions | F1 foot | agree foot | free flagged foot | F1 leg | "
            "free flagged leg | delay med / p95 ms (foot) | misses (foot) | "
            "ρ per-contact median / pooled (foot) | targets foot | targets leg |")
    lines = [head, "|" + "---|" * 12]
    for env_id, groups in results.items():
        for group, entry in groups.items():
            if group == "constants":
                ft, lt = entry[det]["foot"], entry[det]["leg"]
                n = ft["constants"]
                lines.append(
                    f"| {env_id} | 27 constants: median (min–max), worst {ft['worst']} | "
                    f"{_mmm(ft, 'f1')} | {_mmm(ft, 'agreement')} | "
                    f"{_mmm(ft, 'free_flagged_share', True)} | {_mmm(lt, 'f1')} | "
                    f"{_mmm(lt, 'free_flagged_share', True)} | "
                    f"{_f(ft['delay_median_ms'] and ft['delay_median_ms']['median'], '{:.0f}')}"
                    f" / {_f(ft['delay_p95_ms'] and ft['delay_p95_ms']['max'], '{:.0f}')} "
                    f"(worst p95) | "
                    f"{_mmm(ft, 'miss_share', True)} | "
                    f"{_mmm(ft, 'spearman_per_contact_median')} / "
                    f"{_f(ft['spearman_pooled'] and ft['spearman_pooled']['median'], '{:.2f}')}"
                    f" | "
                    f"{ft['targets_met']}/{n} met | {lt['targets_met']}/{n} met |")
                continue
            ft, lt = entry[det]["foot"]["pooled"], entry[det]["leg"]["pooled"]
            lines.append(
                f"| {env_id} | {group} | {_f(ft['f1'])} | {_f(ft['agreement'])} | "
                f"{_share(ft['free_flagged_share'])} | {_f(lt['f1'])} | "
                f"{_share(lt['free_flagged_share'])} | "
                f"{_f(ft['delay_median_ms'], '{:.0f}')} / {_f(ft['delay_p95_ms'], '{:.0f}')} | "
                f"{_share(ft['miss_share'])} | {_f(ft['spearman_per_contact_median'], '{:.2f}')}"
                f" / {_f(ft['spearman_pooled'], '{:.2f}')} | {_mark(ft['targets_met'])} | "
                f"{_mark(lt['targets_met'])} |")
    return "\n".join(lines)


def per_leg_table(cells: list[dict], det: str = "estimator") -> str:
    """F1 and free-swing share per leg (foot truth), the non-constant cells."""
    head = "| terrain | actions | " + " | ".join(f"{leg} F1 / free" for leg in LEGS) + " |"
    lines = [head, "|" + "---|" * (2 + len(LEGS))]
    for c in cells:
        if c["group"].startswith("const("):
            continue
        m = c["metrics"][det]["foot"]
        legs = " | ".join(f"{_f(m[leg]['f1'])} / {_share(m[leg]['free_flagged_share'])}"
                          for leg in LEGS)
        lines.append(f"| {c['env_id']} | {c['group']} | {legs} |")
    return "\n".join(lines)


def arrange(cells: list[dict], detectors: list[str]) -> dict:
    """``{env_id: {group: {det: {truth: pooled / per leg}}}}`` with the constants folded."""
    out: dict = {}
    for env_id in dict.fromkeys(c["env_id"] for c in cells):
        mine = [c for c in cells if c["env_id"] == env_id]
        groups: dict = {}
        for c in mine:
            if not c["group"].startswith("const("):
                groups[c["group"]] = c["metrics"]
        consts = [c for c in mine if c["group"].startswith("const(")]
        if consts:
            groups["constants"] = {det: {t: constants_summary(consts, det, t) for t in TRUTHS}
                                   for det in detectors}
        out[env_id] = groups
    return out


# ---------------------------------------------------------------------- command


def groups_for(kinds: list[str]) -> list[str]:
    out = []
    for kind in kinds:
        out += [constant_name(a) for a in CONSTANT_ACTIONS] if kind == "constants" else [kind]
    return out


def _rate_key(control_hz: float) -> str:
    return f"{control_hz:g}"


def rate_definitions(control_hz: float) -> dict:
    """The grid's windows and tick at ``control_hz``: times, and their ticks at the rate."""
    return {"control_hz": float(control_hz), "tick_ms": tick_ms(control_hz),
            "free_margin_ms": FREE_MARGIN_MS,
            "free_margin_ticks": ms_to_ticks(FREE_MARGIN_MS, control_hz),
            "min_event_ms": MIN_EVENT_MS,
            "min_event_ticks": ms_to_ticks(MIN_EVENT_MS, control_hz)}


DETECTOR_NOTES = {
    "fixed": "the env's model and filter, fixed threshold at the same quantile",
    "hung": f"{HUNG_MODEL} ANN (hung robot only) + its calibration, same readings",
    "raw": "the body ANN's raw residual |T_m - T_p| over its calibrated threshold, no filter",
    "model_based": "fixed-base PyBullet inverse dynamics + the motor friction + its "
                   "calibrated filter: the body's motion is missing",
}


def cell_detectors(cells: list[dict]) -> list[str]:
    """The detectors the cells scored, the env's own first, in the order they ran."""
    return list(cells[0]["metrics"])


def grid_payload(cells: list[dict], control_hz: float, args, wall: float,
                 rates: list[float] | None = None) -> dict:
    """One rate's grid as ``results.json`` holds it (``rates``: the rates of the run it came
    from, when it ran several)."""
    detectors = cell_detectors(cells)
    specs = detector_specs(tuple(args.compare))
    described = {"estimator": {"estimator": args.estimator,
                               "note": "the env's own estimator, its calibration at the rate"}}
    for label, (name, options) in specs.items():
        described[label] = (cells[0]["left_out"][label] if label in cells[0]["left_out"]
                            else {"estimator": name, "options": options,
                                  "note": DETECTOR_NOTES.get(label, "a registered estimator "
                                                             "re-run on the same readings")})
    return {
        "command": "quadimpact-evaluate-in-env",
        "control_hz": float(control_hz), "rates_run": rates,
        "steps": args.steps, "episodes": args.episodes, "first_seed": TEST_SEED_BASE,
        "encoder_bits": args.encoder_bits, "estimator": args.estimator,
        "compact": bool(getattr(args, "compact_json", False)),
        "compare": list(args.compare),
        "terrains": args.terrains, "groups": args.groups, "workers": args.workers,
        "wall_seconds": wall,
        "definitions": {
            "contact_force_n": CONTACT_THRESHOLD, **rate_definitions(control_hz),
            "random_action_seed": f"default_rng([{RANDOM_ACTION_SALT}, course seed])",
            "targets": {"f1_min": TARGET_F1, "free_flagged_max": TARGET_FREE_FLAGGED},
        },
        "detectors": described,
        "summary": arrange(cells, detectors),
        "cells": cells,
    }


def main(argv: list[str] | None = None) -> None:
    from quadenv import ENV_IDS, EVENT_ENV_IDS

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS,
                        help="env steps per episode (the env's default step at the rate: "
                             "12 ticks at 500 Hz, 25 at 1 kHz; fewer if it ends)")
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES,
                        help="episodes per cell, course seeds TEST_SEED_BASE + i")
    parser.add_argument("--terrains", nargs="+", default=list(ENV_IDS),
                        choices=list(ENV_IDS) + list(EVENT_ENV_IDS),
                        help="env IDs (the policy group runs on their terrains' envs of the "
                             "shipped policy's family)")
    parser.add_argument("--groups", nargs="+", default=list(GROUP_KINDS), choices=GROUP_KINDS,
                        help="action groups (constants = the 27 constant actions)")
    parser.add_argument("--workers", type=int, default=2,
                        help="worker processes (1 runs in this process)")
    parser.add_argument("--estimator", default=DEFAULT_ESTIMATOR,
                        help="the env's own estimator, by registered name "
                             f"(estimator.registry; default {DEFAULT_ESTIMATOR})")
    parser.add_argument("--compare", nargs="*", default=None,
                        help="registered estimators re-run on every episode's readings beside "
                             f"the baselines (fixed, hung, raw, model_based); default {COMPARED}"
                             " less the env's own; none: --compare alone")
    parser.add_argument("--compact-json", action="store_true",
                        help="results.json keeps each cell's metrics of the env's own estimator "
                             "only, pooled over the legs (the summary keeps every detector's; "
                             "the tables are the same): a grid of many detectors in a small file")
    parser.add_argument("--encoder-bits", type=int, default=None,
                        help="motor encoder bits (default: the env's sensors)")
    parser.add_argument("--control-hz", type=float, default=CONTROL_RATE_HZ,
                        help="control (= physics) rate of every env and detector, Hz "
                             f"(default {CONTROL_RATE_HZ:g}); the calibrations at that rate")
    parser.add_argument("--rates", type=float, nargs="+", default=None,
                        help="run the grid at each of these rates (Hz) on the same seeds and "
                             "write a side-by-side table of the env's estimator (the first "
                             "rate is compared with each other); each rate's full grid goes "
                             "to <out>/<rate>hz/. Overrides --control-hz")
    parser.add_argument("--grid-out", type=Path, default=None,
                        help="with --rates: also write the grid of the default rate "
                             f"({CONTROL_RATE_HZ:g} Hz) here, as a single-rate run writes it")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default results/in_env; with --rates "
                             "results/control_rate)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.episodes < 1 or args.workers < 1:
        parser.error("need --steps, --episodes and --workers >= 1")
    if args.compare is None:
        args.compare = list(default_compare(args.estimator))
    unknown = sorted(set([args.estimator, *args.compare]) - set(estimator_names()))
    if unknown:
        parser.error(f"unknown estimators {unknown}; registered: {', '.join(estimator_names())}")
    try:
        detector_specs(tuple(args.compare))
    except ValueError as error:
        parser.error(str(error))
    rates = list(dict.fromkeys(args.rates)) if args.rates else [args.control_hz]
    if any(not 100.0 <= r <= 2000.0 for r in rates):
        parser.error("rates must be in [100, 2000] Hz")
    if args.grid_out is not None and (not args.rates or CONTROL_RATE_HZ not in rates):
        parser.error(f"--grid-out needs --rates including {CONTROL_RATE_HZ:g}")
    out = args.out or Path("results/control_rate" if args.rates else "results/in_env")
    terrain_of = {**ENV_IDS, **EVENT_ENV_IDS}
    policy_config = None
    if "policy" in args.groups:  # fail fast on a missing policy, before spawning workers
        from agents.policy import SavedPolicy, pretrained_dir

        policy_config = SavedPolicy(pretrained_dir()).config
    start = time.perf_counter()
    # Group-major, terrains interleaved (and the rates), so both workers stay busy to the
    # end; the policy runs on each terrain's env of its own family.
    jobs = [(policy_config.terrain_env_id(terrain_of[env_id]) if group == "policy" else env_id,
             group, args.episodes, args.steps, TEST_SEED_BASE, args.encoder_bits, rate,
             args.estimator, tuple(args.compare))
            for group in groups_for(args.groups) for env_id in dict.fromkeys(args.terrains)
            for rate in rates]
    if args.workers == 1:
        cells = [_run_cell_args(job) for job in jobs]
    else:
        with ProcessPoolExecutor(args.workers, mp_context=SPAWN) as pool:
            cells = list(pool.map(_run_cell_args, jobs))
    wall = time.perf_counter() - start
    order = {terrain_of[env_id]: i for i, env_id in reversed(list(enumerate(args.terrains)))}
    # By terrain, then QuadImpact-v0's family first; stable: group order kept per env.
    cells.sort(key=lambda c: (order[terrain_of[c["env_id"]]], c["env_id"] in EVENT_ENV_IDS))
    payloads = {}
    for rate in rates:
        mine = [c for c in cells if c["control_hz"] == rate]
        payloads[rate] = grid_payload(mine, rate, args, wall, rates if args.rates else None)
    if not args.rates:
        write_outputs(payloads[rates[0]], out)
        return
    for rate, payload in payloads.items():
        write_outputs(payload, out / f"{_rate_key(rate)}hz", echo=False)
    if args.grid_out is not None:
        write_outputs(payloads[CONTROL_RATE_HZ], args.grid_out, echo=False)
    write_side_by_side(payloads, out)


def _rounded(value):
    """Floats to 4 significant digits for a compact JSON."""
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(f"{value:.4g}")
    return value


def _command(payload: dict) -> str:
    bits = payload.get("encoder_bits")
    flag = f" --encoder-bits {bits}" if bits else ""
    rate = payload.get("control_hz", LEGACY_CONTROL_HZ)
    rate_flag = "" if rate == CONTROL_RATE_HZ else f" --control-hz {rate:g}"
    # The estimators by name: the defaults may change, the command must not.
    estimators = ""
    if "estimator" in payload:
        estimators = f" --estimator {payload['estimator']} --compare " + " ".join(
            payload.get("compare", []))
    terrains = " --terrains " + " ".join(payload["terrains"]) if payload.get("terrains") else ""
    groups = payload.get("groups")
    group_flag = "" if not groups or groups == list(GROUP_KINDS) else " --groups " + " ".join(
        groups)
    compact = " --compact-json" if payload.get("compact") else ""
    return (f"quadimpact-evaluate-in-env --steps {payload['steps']} "
            f"--episodes {payload['episodes']}{flag}{rate_flag}{terrains}{group_flag}"
            f"{estimators}{compact}")


def _rates_note(payload: dict) -> str:
    rates = payload.get("rates_run")
    if not rates:
        return f"wall time {payload['wall_seconds']:.0f} s with {payload['workers']} workers"
    return (f"written from one run of the grid at {' and '.join(f'{r:g}' for r in rates)} Hz "
            f"(`--rates {' '.join(f'{r:g}' for r in rates)}`) on the same seeds, wall time "
            f"{payload['wall_seconds']:.0f} s for all of them with {payload['workers']} "
            "workers")


def compacted(payload: dict) -> dict:
    """``payload`` with each cell's metrics cut to the env's own estimator, pooled over the
    legs (``--compact-json``): the summary keeps every detector's figures per group (and the
    constants' spread), the tables are written from the whole grid first."""
    cells = []
    for cell in payload["cells"]:
        own = {truth: {"pooled": m["pooled"]} for truth, m in cell["metrics"]["estimator"].items()}
        cells.append({**cell, "metrics": {"estimator": own}})
    return {**payload, "cells": cells}


def write_outputs(payload: dict, out: Path, echo: bool = True) -> None:
    """``results.json`` and ``results.md`` (tables) to ``out``, atomically; prints the md."""
    steps, episodes, wall = payload["steps"], payload["episodes"], payload["wall_seconds"]
    first_seed = payload["first_seed"]
    cells = payload["cells"]
    detectors = cell_detectors(cells)
    bits = payload.get("encoder_bits")
    d = payload["definitions"]
    rate = payload.get("control_hz", LEGACY_CONTROL_HZ)
    ticks_per_step = cells[0].get("ticks_per_step", 25)
    step_ms = ticks_per_step * d["tick_ms"]
    md = ["# In-env evaluation of the impact estimator\n",
          f"`{_command(payload)}`: {episodes} episodes per cell on the test courses (seeds "
          f"{first_seed}+), up to {steps} env steps ({steps * step_ms / 1000:g} s: "
          f"{ticks_per_step} ticks of {d['tick_ms']:g} ms each) at {rate:g} Hz, difficulty 1; "
          f"{_rates_note(payload)}. Every env and detector runs at {rate:g} Hz with the "
          f"calibrations of that rate. Truth: normal force ≥ 1 N on "
          f"the foot link (foot) or on any link of the leg (leg). Free swing: commanded swing, "
          f"no true contact within ±{d['free_margin_ms']:g} ms ({d['free_margin_ticks']} "
          f"ticks). Misses are left out of the delay "
          f"percentiles and given as a share of touchdowns. ρ: Spearman of |F| with the true "
          f"normal force, median over contacts of ≥ {d['min_event_ms']:g} ms "
          f"({d['min_event_ticks']} ticks) / pooled over "
          f"their ticks. Targets (issue 11): F1 ≥ {TARGET_F1} and ≤ "
          f"{100 * TARGET_FREE_FLAGGED:g} % free swing ticks flagged. Sensors: the env's "
          f"defaults{f' with a {bits}-bit motor encoder' if bits else ''}.\n"]
    if rate != LEGACY_CONTROL_HZ and "policy" in payload.get("groups", []):
        md.append(f"The shipped policy was trained at {LEGACY_CONTROL_HZ:g} Hz (25 ticks a "
                  f"step); its rows here run it at {rate:g} Hz, a step of {step_ms:g} ms, "
                  "outside the rate it was trained at.\n")
    own = payload.get("estimator", PAPER_ESTIMATOR)  # grids before issue 32 ran the ann-ukf
    titles = {**ESTIMATOR_TITLES,
              "estimator": f"The env's estimator, {ESTIMATOR_TITLES.get(own, own)}",
              "fixed": "The same body ANN and filter with a fixed threshold (same quantile)",
              "hung": "The hung-robot model (extended ANN + its calibrated filter; no IMU)",
              "raw": "Raw residual baseline (|T_m − T_p| over the calibrated threshold, "
                     "no filter)",
              "model_based": "Model-based baseline (fixed-base PyBullet inverse dynamics + "
                             "its calibrated filter; the body's motion is not modelled)"}
    names = {det: (f"estimator ({own})" if det == "estimator" else
                   f"{det} ({payload['detectors'][det]['estimator']})"
                   if isinstance(payload["detectors"].get(det), dict)
                   and payload["detectors"][det]["estimator"] != det else det)
             for det in detectors}
    md.append(f"## Every detector on this grid\n\nPooled over the cells (F1 and the free "
              f"swing share from their summed counts; the delay and ρ the median of the cells' "
              f"medians); *random*: the uniform random actions' cells, one per terrain. Issue "
              f"32's targets per random cell: any-link F1 ≥ {TARGET_ANY_LINK_F1} and ≤ "
              f"{100 * TARGET_ANY_LINK_FREE:g} % of free swing ticks flagged; ρ median ≥ "
              f"{TARGET_SPEARMAN}.\n\n"
              f"{overview_table(detector_overview(cells, detectors), names)}\n")
    for det in detectors:
        title = titles.get(det, f"{det} (a registered estimator, re-run on the same "
                                "readings)")
        md.append(f"## {title}\n\n{markdown_table(payload['summary'], det)}\n")
    for label, note in payload["detectors"].items():
        if isinstance(note, str):
            md.append(f"{label} is {note}.\n")
    md.append(f"## The env's estimator per leg (foot truth): F1 / free swing ticks flagged\n\n"
              f"{per_leg_table(cells)}\n")
    text = "\n".join(md)
    write_results(out, _rounded(compacted(payload) if payload.get("compact") else payload),
                  text, indent=1)
    if echo:
        print(text)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} ({wall:.0f} s)")


# ---------------------------------------------------------------------- rates side by side

TARGET_F1_DELTA = 0.01  # the rates agree: |F1 - F1 at the reference rate| at most this
TARGET_FREE_DELTA = 0.005  # and the free swing share within 0.5 percentage point


def pooled_over(cells: list[dict], det: str = "estimator", truth: str = "foot") -> dict:
    """F1 and the free swing share of ``cells`` pooled (their confusion counts and free
    ticks summed), and the median of their delays' and forces' medians."""
    counts = np.sum([_pooled(c, det, truth)["confusion"] for c in cells], axis=0)
    f1, agreement = f1_agreement(counts)
    free = sum(_pooled(c, det, truth)["free_swing_ticks"] for c in cells)
    flagged = sum(_pooled(c, det, truth)["free_flagged_ticks"] for c in cells)
    return {"cells": len(cells), "f1": f1, "agreement": agreement, "free_swing_ticks": free,
            "free_flagged_share": flagged / free if free else None,
            "touchdowns": sum(_pooled(c, det, truth)["touchdowns"] for c in cells),
            "misses": sum(_pooled(c, det, truth)["misses"] for c in cells)}


def _row(cells: list[dict]) -> dict:
    """The side-by-side figures of one row (one cell, or the constants pooled)."""
    foot, leg = pooled_over(cells), pooled_over(cells, truth="leg")

    def median_of(key: str) -> float | None:
        vals = [_pooled(c, "estimator", "foot")[key] for c in cells]
        vals = [v for v in vals if v is not None]
        return float(np.median(vals)) if vals else None

    return {"f1_foot": foot["f1"], "f1_leg": leg["f1"],
            "free_flagged_foot": foot["free_flagged_share"],
            "free_flagged_leg": leg["free_flagged_share"],
            "touchdowns": foot["touchdowns"], "misses": foot["misses"],
            "miss_share": foot["misses"] / foot["touchdowns"] if foot["touchdowns"] else None,
            "delay_median_ms": median_of("delay_median_ms"),
            "delay_p95_ms": median_of("delay_p95_ms"),
            "force_at_detection_median_n": median_of("force_at_detection_median_n"),
            "spearman_per_contact_median": median_of("spearman_per_contact_median")}


TARGET_ANY_LINK_F1 = 0.95  # issue 32: any-link F1 under random actions, every terrain...
TARGET_ANY_LINK_FREE = 0.01  # ...with at most 1 % of free swing ticks flagged
TARGET_SPEARMAN = 0.85  # and the per-contact Spearman's median in the env


def detector_overview(cells: list[dict], detectors: list[str]) -> dict:
    """Per detector: the whole grid and the random-action cells pooled (F1 and free share
    from summed counts; delay and ρ the median of the cells' medians, foot truth), the
    worst random cell, and how many random cells meet issue 32's any-link targets."""
    random = [c for c in cells if c["group"] == "random"]

    def figures(selection: list[dict], det: str) -> dict | None:
        if not selection:
            return None
        leg = pooled_over(selection, det, "leg")

        def median_of(key: str) -> float | None:
            vals = [_pooled(c, det, "foot")[key] for c in selection]
            vals = [v for v in vals if v is not None]
            return float(np.median(vals)) if vals else None

        return {"cells": len(selection), "f1_leg": leg["f1"],
                "free_flagged_leg": leg["free_flagged_share"],
                "delay_median_ms": median_of("delay_median_ms"),
                "spearman_per_contact_median": median_of("spearman_per_contact_median")}

    out = {}
    for det in detectors:
        legs = [_pooled(c, det, "leg") for c in random]
        within = sum((m["f1"] or 0.0) >= TARGET_ANY_LINK_F1
                     and (m["free_flagged_share"] or 0.0) <= TARGET_ANY_LINK_FREE for m in legs)
        out[det] = {"all": figures(cells, det), "random": figures(random, det),
                    "random_worst_f1_leg": min((m["f1"] for m in legs if m["f1"] is not None),
                                               default=None),
                    "random_worst_free_leg": max((m["free_flagged_share"] for m in legs
                                                  if m["free_flagged_share"] is not None),
                                                 default=None),
                    "random_cells_within_targets": [int(within), len(random)]}
    return out


def overview_table(overview: dict, names: dict[str, str]) -> str:
    """``detector_overview`` as a markdown table, one row per detector."""
    lines = ["| detector | F1 leg, all cells | free flagged leg, all | F1 leg, random | "
             "free flagged leg, random | worst random cell: F1 leg / free leg | "
             "random cells within targets | delay median, random (ms) | "
             "ρ per contact, random (foot) |", "|" + "---|" * 9]
    for det, o in overview.items():
        a, r = o["all"], o["random"] or {}
        within = o["random_cells_within_targets"]
        lines.append(
            f"| {names.get(det, det)} | {_f(a['f1_leg'])} | {_share(a['free_flagged_leg'])} | "
            f"{_f(r.get('f1_leg'))} | {_share(r.get('free_flagged_leg'))} | "
            f"{_f(o['random_worst_f1_leg'])} / {_share(o['random_worst_free_leg'])} | "
            f"{within[0]}/{within[1]} | {_f(r.get('delay_median_ms'), '{:.0f}')} | "
            f"{_f(r.get('spearman_per_contact_median'), '{:.2f}')} |")
    return "\n".join(lines)


def side_by_side(payloads: dict[float, dict]) -> dict:
    """Per terrain x action group (the 27 constants pooled into one row) and over the whole
    grid, the env's estimator at each rate; the deltas of each rate to the first rate's and
    whether they are within ``TARGET_F1_DELTA`` / ``TARGET_FREE_DELTA`` (foot and leg)."""
    rates = list(payloads)
    rows: list[dict] = []
    keys = [(c["env_id"], c["group"]) for c in payloads[rates[0]]["cells"]]

    def cells_of(rate: float, env_id: str | None, group: str | None) -> list[dict]:
        return [c for c in payloads[rate]["cells"]
                if (env_id is None or c["env_id"] == env_id)
                and (group is None or c["group"] == group
                     or (group == "constants" and c["group"].startswith("const(")))]

    labels = []
    for env_id, group in keys:
        label = (env_id, "constants" if group.startswith("const(") else group)
        if label not in labels:
            labels.append(label)
    labels.append(("all cells", None))
    for env_id, group in labels:
        entry = {"env_id": env_id, "group": group or "all", "rates": {}}
        for rate in rates:
            mine = cells_of(rate, None if env_id == "all cells" else env_id, group)
            entry["rates"][_rate_key(rate)] = _row(mine)
        ref = entry["rates"][_rate_key(rates[0])]
        entry["deltas"] = {}
        for rate in rates[1:]:
            other = entry["rates"][_rate_key(rate)]
            delta = {}
            for key in ("f1_foot", "f1_leg", "free_flagged_foot", "free_flagged_leg"):
                a, b = ref[key], other[key]
                delta[key] = None if a is None or b is None else a - b
            delta["within_targets"] = all(
                v is not None and abs(v) <= (TARGET_F1_DELTA if k.startswith("f1")
                                             else TARGET_FREE_DELTA) + 1e-12
                for k, v in delta.items())
            entry["deltas"][_rate_key(rate)] = delta
        rows.append(entry)
    return {"reference_hz": rates[0], "rates": rates, "rows": rows,
            "targets": {"f1_delta_max": TARGET_F1_DELTA,
                        "free_flagged_delta_max": TARGET_FREE_DELTA}}


def side_by_side_table(table: dict) -> str:
    rates = table["rates"]
    ref = _rate_key(rates[0])
    others = [_rate_key(r) for r in rates[1:]]

    def both(row: dict, key: str, fmt) -> str:
        return " / ".join(fmt(row["rates"][_rate_key(r)][key]) for r in rates)

    def f3(v) -> str:
        return _f(v)

    def f0(v) -> str:
        return _f(v, "{:.0f}")

    def f2(v) -> str:
        return _f(v, "{:.2f}")

    def pp(v) -> str:
        return "-" if v is None else f"{100 * v:+.2f} pp"

    def dd(v) -> str:
        return "-" if v is None else f"{v:+.3f}"

    head = ("| terrain | actions | F1 foot | F1 leg | free flagged foot | free flagged leg | "
            "delay median / p95 ms (foot) | misses (foot) | true force at detection N | "
            "ρ per-contact median | " + " | ".join(
                f"Δ F1 foot / leg, Δ free foot / leg ({ref} − {o} Hz)" for o in others)
            + " |")
    lines = [head, "|" + "---|" * (10 + len(others))]
    for row in table["rows"]:
        delays = " / ".join(f"{f0(row['rates'][_rate_key(r)]['delay_median_ms'])}, "
                            f"{f0(row['rates'][_rate_key(r)]['delay_p95_ms'])}" for r in rates)
        misses = " / ".join(f"{row['rates'][_rate_key(r)]['misses']} of "
                            f"{row['rates'][_rate_key(r)]['touchdowns']}" for r in rates)
        deltas = []
        for o in others:
            d = row["deltas"][o]
            deltas.append(f"{dd(d['f1_foot'])} / {dd(d['f1_leg'])}, {pp(d['free_flagged_foot'])}"
                          f" / {pp(d['free_flagged_leg'])} "
                          f"({'within' if d['within_targets'] else 'outside'})")
        group = row["group"]
        if group == "constants":
            group = "27 constants, pooled"
        lines.append(
            f"| {row['env_id']} | {group} | {both(row, 'f1_foot', f3)} | "
            f"{both(row, 'f1_leg', f3)} | {both(row, 'free_flagged_foot', _share)} | "
            f"{both(row, 'free_flagged_leg', _share)} | {delays} | {misses} | "
            f"{both(row, 'force_at_detection_median_n', f0)} | "
            f"{both(row, 'spearman_per_contact_median', f2)} | " + " | ".join(deltas) + " |")
    return "\n".join(lines)


def write_side_by_side(payloads: dict[float, dict], out: Path) -> None:
    """``results.json`` (the table's figures; each rate's grid is in ``<rate>hz/``) and
    ``results.md`` of a ``--rates`` run to ``out``."""
    table = side_by_side(payloads)
    rates = table["rates"]
    first = payloads[rates[0]]
    steps, episodes = first["steps"], first["episodes"]
    cmd = (f"quadimpact-evaluate-in-env --rates {' '.join(_rate_key(r) for r in rates)} "
           f"--steps {steps} --episodes {episodes} --out {out.as_posix()}")
    if first.get("encoder_bits"):
        cmd += f" --encoder-bits {first['encoder_bits']}"
    per_rate = []
    for rate in rates:
        p = payloads[rate]
        d = p["definitions"]
        tps = p["cells"][0].get("ticks_per_step")
        per_rate.append(f"{rate:g} Hz: a step of {tps} ticks ({tps * d['tick_ms']:g} ms), "
                        f"free swing margin ±{d['free_margin_ms']:g} ms = "
                        f"{d['free_margin_ticks']} ticks, per-contact ρ on contacts of ≥ "
                        f"{d['min_event_ms']:g} ms = {d['min_event_ticks']} ticks; "
                        f"{sum(c['ticks'] for c in p['cells'])} scored ticks, "
                        f"{sum(c['sim_seconds'] for c in p['cells']):.0f} s of episode time "
                        f"in the workers")
    grid = table["rows"][-1]
    verdicts = []
    for o in rates[1:]:
        d = grid["deltas"][_rate_key(o)]
        per_row = sum(r["deltas"][_rate_key(o)]["within_targets"] for r in table["rows"][:-1])
        verdicts.append(
            f"{rates[0]:g} Hz against {o:g} Hz over the whole grid: ΔF1 foot "
            f"{d['f1_foot']:+.4f}, leg {d['f1_leg']:+.4f} (target |Δ| ≤ {TARGET_F1_DELTA}); "
            f"Δ free swing ticks flagged foot {100 * d['free_flagged_foot']:+.2f} pp, leg "
            f"{100 * d['free_flagged_leg']:+.2f} pp (target |Δ| ≤ {100 * TARGET_FREE_DELTA:g} "
            f"pp): {'met' if d['within_targets'] else 'missed'}; rows within both targets: "
            f"{per_row} of {len(table['rows']) - 1}")
    mb = {f"{r:g}": payloads[r]["detectors"].get("model_based", "not run") for r in rates}
    mb_lines = [f"* {r} Hz: " + ("included (its shipped calibration of that rate)"
                                 if isinstance(v, dict) else v) for r, v in mb.items()]
    md = ["# The impact estimator at two control rates, side by side\n",
          f"`{cmd}` (regenerates this page and each rate's full grid in "
          f"`<rate>hz/results.md`): the in-env grid of `quadimpact-evaluate-in-env` "
          f"(terrains × action groups; {episodes} episodes per cell, up to {steps} env steps, "
          f"on the unseen test courses, seeds {first['first_seed']}+, the same at every rate) "
          f"at {' and '.join(f'{r:g} Hz' for r in rates)}, every env and detector built at "
          f"the rate with the shipped calibrations of that rate; wall time "
          f"{first['wall_seconds']:.0f} s with {first['workers']} workers for all rates. "
          f"Windows are times, converted to ticks at each rate (rounded up):\n",
          *[f"* {line}" for line in per_rate], "",
          "The env's estimator (body ANN with the IMU, its calibrated filter and "
          "state-dependent threshold, continuous mode); each figure is "
          f"{' / '.join(f'{r:g} Hz' for r in rates)}. The 27 constant actions of a terrain "
          "are pooled into one row (F1 and free share from their summed counts; delays, force "
          "and ρ the median of the cells' medians); `all cells` pools the whole grid. A step "
          "is not the same time at both rates (the env's default step nearest 40 Hz), so an "
          f"episode of {steps} steps is {steps} policy decisions at either rate.\n",
          side_by_side_table(table), "",
          "## Targets\n", *[f"* {v}" for v in verdicts], "",
          "## Model-based baseline\n", *mb_lines, ""]
    if "policy" in first.get("groups", []):
        md.append(f"The shipped policy was trained at {LEGACY_CONTROL_HZ:g} Hz; its rows at "
                  "other rates run it outside the rate it was trained at (its actions then "
                  "differ, not only the estimator).\n")
    text = "\n".join(md)
    write_results(out, _rounded({"command": cmd, "rates": rates, "side_by_side": table,
                                 "model_based": mb,
                                 "grids": {f"{r:g}": f"{_rate_key(r)}hz/results.json"
                                           for r in rates}}), text, indent=1)
    print(text)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'}")


if __name__ == "__main__":
    main()
