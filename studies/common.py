"""What the studies share: the terrains, the course seed bases and the spawn context (each
re-exported from its one home), per-course outcome rows, running tasks in local processes
or on a Ray cluster, training rates from a run's TensorBoard logs, and where the checkout
keeps its results. Imports no module of ``studies``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agents.rollout import (
    SCRIPTED_SEED_BASE,
    SPAWN,
    TEST_SEED_BASE,
    TUNING_SEED_BASE,
    VALIDATION_SEED_BASE,
)
from quadenv import EVENT_ENV_IDS
from quadenv.terrain import TERRAIN_KINDS

TERRAINS = TERRAIN_KINDS
TERRAIN_ENVS = {terrain: env_id for env_id, terrain in EVENT_ENV_IDS.items()}
# The checkout's results folder (beside this package): where a study finds what another
# wrote, whatever the working directory.
CHECKOUT_RESULTS = Path(__file__).resolve().parents[1] / "results"
ROW_KEYS = ("seed", "success", "fall", "distance", "fall_reason")  # a test course's row

__all__ = ["CHECKOUT_RESULTS", "ROW_KEYS", "SCRIPTED_SEED_BASE", "SPAWN", "TERRAINS",
           "TERRAIN_ENVS", "TEST_SEED_BASE", "TUNING_SEED_BASE", "VALIDATION_SEED_BASE",
           "checkout_results", "median_rate", "outcome_rows", "run_local", "run_ray",
           "training_segments"]


def checkout_results(*parts: str) -> Path:
    """``CHECKOUT_RESULTS / parts``: a study's input default, never the working directory's."""
    return CHECKOUT_RESULTS.joinpath(*parts)


def outcome_rows(episodes) -> list[dict]:
    """Episodes (``EpisodeStats``) as the studies' per-course rows (``ROW_KEYS``)."""
    return [{"seed": e.seed, "success": float(e.success), "fall": float(e.fall is not None),
             "distance": e.distance, "fall_reason": e.fall} for e in episodes]


def run_local(tasks: list[tuple[Callable, tuple]], workers: int) -> list:
    with ProcessPoolExecutor(workers, mp_context=SPAWN) as pool:
        futures = [pool.submit(fn, *args) for fn, args in tasks]
        return [f.result() for f in futures]


def run_ray(tasks: list[tuple[Callable, tuple]], address: str) -> list:
    """The tasks as Ray tasks (one CPU each) on the cluster at ``address`` ("auto": the one
    this machine belongs to)."""
    try:
        import ray  # (deferred: an optional extra)
    except ImportError:
        raise SystemExit("--ray needs Ray: pip install 'quadimpact[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    remote = {}
    refs = []
    for fn, args in tasks:
        remote.setdefault(fn, ray.remote(num_cpus=1)(fn))
        refs.append(remote[fn].remote(*args))
    return ray.get(refs)


def training_segments(run: Path) -> list[dict]:
    """One record per process that trained ``run`` (a resumed run has several), from its
    TensorBoard events, oldest first: ``first_step`` and ``last_step``, its first and last
    logged rollouts; ``seconds`` between them, pauses included; ``steps_per_s``, the median
    rate from one logged rollout to the next (None with one rollout), which a pause moves
    little. A killed process's last rollouts before its kill may be missing (the events
    file was not flushed)."""
    # (deferred: TensorBoard is slow to import)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    segments = []
    for events in Path(run).glob("tb/*/events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        if "time/fps" not in accumulator.Tags()["scalars"]:
            continue  # killed before its first rollout was logged
        logged = accumulator.Scalars("time/fps")
        steps = np.array([e.step for e in logged], dtype=float)
        times = np.array([e.wall_time for e in logged])
        rates = np.diff(steps) / np.maximum(np.diff(times), 1e-9)
        segments.append({"first_step": int(steps[0]), "last_step": int(steps[-1]),
                         "seconds": float(times[-1] - times[0]),
                         "steps_per_s": float(np.median(rates)) if rates.size else None,
                         "started": float(times[0])})
    segments.sort(key=lambda s: s.pop("started"))
    return segments


def median_rate(segments: Iterable[dict], up_to_step: int | None = None) -> float | None:
    """The median env steps/s of ``training_segments`` records (those that began at or
    before ``up_to_step``, if given); None when none has a rate."""
    rates = [s["steps_per_s"] for s in segments if s["steps_per_s"] is not None
             and (up_to_step is None or s["first_step"] <= up_to_step)]
    return float(np.median(rates)) if rates else None
