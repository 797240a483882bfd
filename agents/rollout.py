"""Run a policy for whole episodes on seeded courses and summarise what happened.

A policy is any callable ``obs -> action`` (e.g. the zero action, the nominal gait, or a
trained SB3 model's ``predict``). Used by ``agents.evaluate``, the training callbacks and the
studies (``studies``).

The one home of the project's course seed bases and of its worker processes' start method.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

Policy = Callable[[np.ndarray], np.ndarray]
# Course seeds: training draws its courses from its own seed's stream; model selection during
# training uses VALIDATION_SEED_BASE + i, reported evaluations TEST_SEED_BASE + i. The
# scripted controller's rules were tried on TUNING_SEED_BASE + 0..7, and its table runs
# SCRIPTED_SEED_BASE + i. Each base owns the SEED_BLOCK seeds from it: the blocks are
# disjoint (tests/test_rollout.py).
VALIDATION_SEED_BASE = 1_000_000
TEST_SEED_BASE = 1_010_000
TUNING_SEED_BASE = 1_020_000
SCRIPTED_SEED_BASE = 1_030_000
SEED_BASES = {"validation": VALIDATION_SEED_BASE, "test": TEST_SEED_BASE,
              "tuning": TUNING_SEED_BASE, "scripted": SCRIPTED_SEED_BASE}
SEED_BLOCK = 10_000
# Worker processes start fresh: forking a parent that has loaded torch or numba can
# deadlock. Every process pool and worker of the project uses this context.
SPAWN = multiprocessing.get_context("spawn")
GRAVITY = 9.81  # m/s^2
MIN_TRANSPORT_M = 0.1  # m: below it an episode's cost of transport is not defined


@dataclass(frozen=True)
class EpisodeStats:
    """One episode's outcome.

    Attributes:
        seed: the course seed passed to ``reset``.
        episode_return: the sum of the rewards.
        success: the base crossed the finish line.
        fall: why it fell (``FallLimits`` reasons), or None.
        distance: forward base displacement, m.
        time: episode length, s; ``time_to_cross`` the same if it succeeded, else None.
        mean_impact, peak_impact: over the steps with a foot in contact, the mean and the
            max of each step's highest true foot normal force, N.
        contact_agreement: share of (tick, leg) where the estimator's contact state equals
            PyBullet's (normal >= 1 N), or None without the estimator.
        contact_f1: F1 of the estimator's contact state against PyBullet's, or None.
        cost_of_transport: the joints' work per weight and distance, sum |tau w| dt /
            (m g d), or None where the robot moved less than ``MIN_TRANSPORT_M``.
    """

    seed: int
    episode_return: float
    success: bool
    fall: str | None
    distance: float
    time: float
    time_to_cross: float | None
    mean_impact: float
    peak_impact: float
    contact_agreement: float | None
    contact_f1: float | None
    cost_of_transport: float | None = None


def zero_policy(action_space: gym.spaces.Box) -> Policy:
    """The nominal gait: always the zero action."""
    zero = np.zeros(action_space.shape, dtype=action_space.dtype)
    return lambda obs: zero


def constant_action(candidate: tuple[float, float, float],
                    shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Swing parameters ``candidate`` (clearance, step length, touchdown offset, each in
    [-1, 1]) on every leg and zero elsewhere (no reflex), as an action of ``shape``: the
    event env's (28,) by default; both env families start with the legs' swing triples."""
    from quadenv.event_env import N_ACTIONS  # (deferred: it loads PyBullet)

    action = np.zeros(shape or (N_ACTIONS,))
    action[:12] = np.tile(np.asarray(candidate, dtype=float), 4)
    return action


def episode_steps(env: gym.Env, policy: Policy, seed: int, options: dict | None = None
                  ) -> Iterator[tuple[np.ndarray | None, float, dict]]:
    """One episode of ``policy`` from ``env.reset(seed=seed, options=options)`` (a policy
    with a ``reset`` method, e.g. a recurrent one, is reset first) until it terminates or is
    truncated.

    Yields ``(action, reward, info)``: first ``(None, 0.0, reset_info)``, then one per
    env step.
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    yield None, 0.0, info
    while True:
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        yield action, float(reward), info
        if terminated or truncated:
            return


def run_episode(env: gym.Env, policy: Policy, seed: int, options: dict | None = None
                ) -> EpisodeStats:
    """One episode (``episode_steps``), summarised."""
    episode = episode_steps(env, policy, seed, options)
    _, _, info = next(episode)
    start_x, dt = info["x_position"], env.unwrapped.dt
    steps, total, impacts, estimated, true, work = 0, 0.0, [], [], [], 0.0
    for _, reward, info in episode:
        steps += 1
        total += reward
        work += float(info["joint_work"])
        impacts.append(float(np.max(info["true_normal_force"])))
        if "estimated_contact_ticks" in info:
            estimated.append(info["estimated_contact_ticks"])
            true.append(info["true_contact_ticks"])
    touching = [f for f in impacts if f >= 1.0]
    agreement = f1 = None
    if estimated:
        est, tru = np.concatenate(estimated), np.concatenate(true)
        agreement = float((est == tru).mean())
        hits = 2 * np.sum(est & tru)
        f1 = float(hits / (hits + np.sum(est ^ tru))) if hits + np.sum(est ^ tru) else 1.0
    success = bool(info["is_success"])
    distance = float(info["x_position"] - start_x)
    robot = env.unwrapped.robot
    transport = (work / (robot.total_mass * GRAVITY * distance)
                 if distance >= MIN_TRANSPORT_M else None)
    return EpisodeStats(
        seed=seed, episode_return=total, success=success, fall=info["fall"] or None,
        distance=distance, time=steps * dt,
        time_to_cross=steps * dt if success else None,
        mean_impact=float(np.mean(touching)) if touching else 0.0,
        peak_impact=max(touching, default=0.0), contact_agreement=agreement, contact_f1=f1,
        cost_of_transport=transport)


def summarise(episodes: Iterable[EpisodeStats]) -> dict[str, float | int | None]:
    """Rates and means over episodes (time to cross over the successful ones only)."""
    eps = list(episodes)
    if not eps:
        raise ValueError("summarise needs at least one episode")

    def mean(values):
        values = [v for v in values if v is not None]
        return float(np.mean(values)) if values else None

    return {
        "episodes": len(eps),
        "return": mean(e.episode_return for e in eps),
        "success_rate": mean(e.success for e in eps),
        "fall_rate": mean(e.fall is not None for e in eps),
        "distance_m": mean(e.distance for e in eps),
        "time_to_cross_s": mean(e.time_to_cross for e in eps),
        "mean_impact_n": mean(e.mean_impact for e in eps),
        "peak_impact_n": mean(e.peak_impact for e in eps),
        "contact_agreement": mean(e.contact_agreement for e in eps),
        "contact_f1": mean(e.contact_f1 for e in eps),
        "cost_of_transport": mean(e.cost_of_transport for e in eps),
    }


def validation_summary(env: gym.Env, policy: Policy, episodes: int,
                       levels: tuple[int, ...] = ()) -> dict:
    """``summarise`` of ``policy`` on the validation courses ``VALIDATION_SEED_BASE + i``,
    i < ``episodes`` (model selection in training). On a ladder env, course i is at level
    ``levels[i % len(levels)]``, and ``"success_by_level"`` maps each level to its success
    rate."""
    levels = tuple(levels)
    rows = [run_episode(env, policy, VALIDATION_SEED_BASE + i,
                        {"level": levels[i % len(levels)]} if levels else None)
            for i in range(episodes)]
    summary = summarise(rows)
    if levels:
        summary["success_by_level"] = success_by_level(
            [levels[i % len(levels)] for i in range(episodes)], [r.success for r in rows])
    return summary


def success_by_level(levels: list[int], successes: list) -> dict[str, float]:
    """The success rate at each ladder level (keys: the level as a string, in order) of
    courses at ``levels`` with outcomes ``successes``."""
    return {str(k): float(np.mean([s for lv, s in zip(levels, successes, strict=True)
                                   if lv == k]))
            for k in sorted(set(levels))}


def episode_rows(episodes: Iterable[EpisodeStats]) -> list[dict]:
    """Episodes as plain dicts (for JSON)."""
    return [asdict(e) for e in episodes]
