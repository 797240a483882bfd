"""``QuadImpactEvents-v0``'s contact features: per leg per env step, from the channel the event
gait reads (the estimated or the true force), so the arms differ only in the channel.

Layout and bounds: ``quadenv.observation.CONTACT_FEATURES``.
"""

from __future__ import annotations

import numpy as np

from quadenv.observation import CONTACT_FEATURES, MAX_TIME_SINCE

N_CONTACT_FEATURES = len(CONTACT_FEATURES)


def step_features(force: np.ndarray, trigger: np.ndarray, swing: np.ndarray,
                  swing_fraction: np.ndarray, collision_fraction: float,
                  touchdown_height: np.ndarray, time_since: np.ndarray) -> np.ndarray:
    """The features of one env step, (4, 7) in ``CONTACT_FEATURES`` order.

    ``force`` (T, 4) N: the channel's force magnitude per tick; ``trigger`` (4,) N: the
    contact level; ``swing``, ``swing_fraction`` (T, 4): the gait's swing flag and time since
    liftoff over the nominal swing time; ``touchdown_height`` (4,) m and ``time_since`` (4,)
    s: the gait's last touchdown (``EventTrot``).
    """
    force = np.asarray(force, dtype=float)
    contact = force >= np.asarray(trigger)[None, :]
    n = force.shape[0]
    any_contact = contact.any(axis=0)
    first = np.where(any_contact, np.argmax(contact, axis=0) / n, 1.0)
    unexpected = (contact & swing & (swing_fraction < collision_fraction)).any(axis=0)
    missing = (~contact & ~swing).any(axis=0)
    return np.stack([
        force.max(axis=0), contact.mean(axis=0), first, unexpected.astype(float),
        missing.astype(float), np.asarray(touchdown_height, dtype=float),
        np.clip(time_since, 0.0, MAX_TIME_SINCE),
    ], axis=-1)


class FeatureHistory:
    """The last ``history`` steps' features, newest first: ``values`` (history, 4, 7)."""

    def __init__(self, history: int) -> None:
        self.values = np.zeros((history, 4, N_CONTACT_FEATURES))

    def reset(self, features: np.ndarray) -> None:
        """Fill every slot with ``features`` (4, 7) (an episode's start: no older steps)."""
        self.values[:] = features

    def push(self, features: np.ndarray) -> None:
        self.values[1:] = self.values[:-1].copy()
        self.values[0] = features

    def block(self, feature: int) -> np.ndarray:
        """One feature over (history, leg), flattened: its observation block."""
        return self.values[:, :, feature].ravel()
