"""The Gymnasium environment and what it needs at run time: the quadruped in PyBullet, its
motors, the swing curve and the trot, terrain, task and observation layout. Imports
``estimator``, never the reverse; the estimator's lab (``estimator_lab``) and the agents
(``agents``) import it.

Importing the package registers the environments (``gymnasium.make("quadenv:QuadImpact-v0")``
works from a fresh process); ``quadenv.QuadImpactEnv`` is the class.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

# Each env truncates its own episodes after 20 s simulated (``base_env.EPISODE_SECONDS``),
# whatever its rate; this is that limit in steps at the default rate (12 ticks at 500 Hz).
MAX_EPISODE_STEPS = 834

ENV_IDS: dict[str, str] = {
    "QuadImpact-v0": "mixed",
    "QuadImpactFlat-v0": "flat",
    "QuadImpactSteps-v0": "steps",
    "QuadImpactObstacles-v0": "obstacles",
}

# The event-driven gait, contact features and the comparison arms (``channel``).
EVENT_ENV_IDS: dict[str, str] = {
    "QuadImpactEvents-v0": "mixed",
    "QuadImpactEventsFlat-v0": "flat",
    "QuadImpactEventsSteps-v0": "steps",
    "QuadImpactEventsObstacles-v0": "obstacles",
}

for _ids, _entry in ((ENV_IDS, "quadenv.env:QuadImpactEnv"),
                     (EVENT_ENV_IDS, "quadenv.event_env:QuadImpactEventEnv")):
    for _env_id, _terrain in _ids.items():
        if _env_id not in registry:
            register(id=_env_id, entry_point=_entry, kwargs={"terrain": _terrain})


def __getattr__(name: str) -> Any:
    # Lazy, so registering the IDs does not load pybullet and the estimator.
    if name == "QuadImpactEnv":
        from quadenv.env import QuadImpactEnv

        return QuadImpactEnv
    if name == "QuadImpactEventEnv":
        from quadenv.event_env import QuadImpactEventEnv

        return QuadImpactEventEnv
    raise AttributeError(f"module 'quadenv' has no attribute {name!r}")


__all__ = ["ENV_IDS", "EVENT_ENV_IDS", "MAX_EPISODE_STEPS", "QuadImpactEnv",
           "QuadImpactEventEnv"]
