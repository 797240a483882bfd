"""An ablation of the contact channel: the same force values at the wrong legs and times.

The study's test (issue 14) of whether a policy uses its channel: each tick's force per leg
is replaced by a value drawn at random from the channel's own recent past, any leg, any tick
of the last ``memory`` ticks. What the channel says (its values, how often it reads contact)
stays; when and where it says it is lost.
"""

from __future__ import annotations

import numpy as np

DEFAULT_MEMORY_TICKS = 1000  # 1 s at 1 kHz: two gait cycles


class ChannelShuffle:
    """Causal shuffling of a (ticks, legs) force stream.

    Args:
        rng: the random source (the env's ``np_random``, so a seeded reset repeats it).
        memory: ticks of the channel's past to draw from.
    """

    def __init__(self, rng: np.random.Generator, memory: int = DEFAULT_MEMORY_TICKS) -> None:
        if memory < 1:
            raise ValueError(f"memory must be >= 1 tick, got {memory}")
        self.rng = rng
        self.memory = memory
        self._past = np.zeros((0, 4))

    def __call__(self, force: np.ndarray) -> np.ndarray:
        """Shuffled ``force`` (T, 4) N: each entry one of the values of the last ``memory``
        ticks (these included), on any leg, drawn uniformly."""
        force = np.asarray(force, dtype=float)
        if force.ndim != 2 or force.shape[1] != 4:
            raise ValueError(f"force must be (ticks, 4), got shape {force.shape}")
        self._past = np.concatenate([self._past, force])[-self.memory:]
        pool = self._past.ravel()
        return pool[self.rng.integers(0, pool.size, size=force.shape)]
