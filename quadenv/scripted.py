"""The scripted event rules: a hand-written controller on the event env's observation
(``QuadImpactEvents-v0``), the nominal trot plus the event gait's default reflexes and two
rules on the contact features, and a heading hold in every arm:

* **heading hold**, in every arm (the gyro is no contact information): the integrated yaw
  rate lengthens the steps of the legs on the side the body turned to (a body with no
  abduction joint that walks onto a slab edge at an angle rolls over);
* **high swings after a collision** (a contact channel only): after a front leg hit
  something in swing the front pair swings at ``HIGH_CLEARANCE`` for ``HIGH_FOR``, and the
  hind pair over ``HIND_DELAY`` (when the bar reaches it); after a hind-leg collision the
  hind pair;
* **terrain following** (``terrain_following``; off by default: on 16 trial courses it
  cost success, docs/studies/scripted.md): each leg's next touchdown offset follows its
  last touchdown height minus the mean over the legs; a touchdown older than
  ``STALE_AFTER`` counts as 0; the pairs (front, hind) use their mean.

With the blind channel the env has no events and no features: the rules are the heading
hold alone. The study of these rules is ``studies.scripted``; the event env runs them under
a policy's action with ``base_controller="scripted"`` (a residual policy).
"""

from __future__ import annotations

import numpy as np

from quadenv.trot import TrotParams

# The rules' constants were tried on the courses TUNING_SEED_BASE + 0..7
# (studies.common); the table runs SCRIPTED_SEED_BASE + i.
STALE_AFTER = 0.6  # s: an older touchdown says nothing about the ground ahead
HIGH_CLEARANCE = 0.6  # clearance action after a collision (0.02 + 0.6 * 0.11 = 0.116 m)
HIGH_FOR = 0.6  # s
# After a front-pair collision the hind pair swings high from 0.4 s to 1.6 s later: the
# hips are 0.37 m apart and the trot covers 0.25-0.45 m/s.
HIND_DELAY = (0.4, 1.6)
FOLLOW_GAIN = 0.5  # share of a detected height step the touchdown offset follows
FOLLOW_DEADBAND = 0.02  # m: smaller differences are the body's own pitch and sag
# The rules read a collision in the newest RULES_HISTORY steps of the observation's contact
# history, whatever its length: they were tried at the env's default history, and a longer
# observation history (a policy's memory) must not stretch their high-swing windows.
RULES_HISTORY = 3
STEER_GAIN = 2.5  # step-length action per rad of heading error
STEER_LIMIT = 0.5
SIDE = np.array([1.0, -1.0, 1.0, -1.0])  # FL, FR, HL, HR: + on the left


class ScriptedController:
    """obs -> action (28,) for one episode of ``QuadImpactEvents-v0`` (make a new one per
    episode: it keeps a heading estimate and timers). ``layout``: the env's
    ``ObservationLayout``; ``dt``: the env step, s."""

    def __init__(self, layout, channel: str, dt: float, trot=None, *,
                 terrain_following: bool = False, high_swings: bool = True) -> None:
        self.layout, self.channel, self.dt = layout, channel, dt
        self.terrain_following, self.high_swings = terrain_following, high_swings
        trot = trot or TrotParams()
        self._offset_low, self._offset_high = trot.touchdown_offset_range
        self.high_from = np.full(4, np.inf)  # per leg: swing high in [high_from, high_until)
        self.high_until = np.zeros(4)
        self.time = 0.0
        self.yaw = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = np.zeros(28, np.float32)
        layout = self.layout
        self.time += self.dt
        # Heading hold, in every arm (the gyro is no contact information): the legs on the
        # side the body turned to step longer.
        self.yaw += float(obs[layout["angular_velocity"]][2]) * self.dt
        steer = np.clip(STEER_GAIN * self.yaw, -STEER_LIMIT, STEER_LIMIT)
        action[1:12:3] = steer * SIDE
        if self.channel not in ("estimated", "true"):
            return action
        if self.terrain_following:
            height = obs[layout["contact_touchdown_height"]][:4]  # the newest step's
            since = obs[layout["contact_time_since_touchdown"]][:4]
            height = np.where(since < STALE_AFTER, height, 0.0)
            # Per pair (the courses are level across the path; a left-right difference would
            # roll a body that has no abduction joint), relative to the mean foot plane.
            pair = np.repeat([height[:2].mean(), height[2:].mean()], 2)
            step = pair - height.mean()
            step = np.where(np.abs(step) > FOLLOW_DEADBAND, FOLLOW_GAIN * step, 0.0)
            offset = np.clip(step, self._offset_low, self._offset_high)
            action[2:12:3] = np.where(offset >= 0, offset / self._offset_high,
                                      -offset / self._offset_low)
        if self.high_swings:
            recent = obs[layout["contact_unexpected_contact"]].reshape(-1, 4)[:RULES_HISTORY]
            hit = recent.max(axis=0) > 0.5  # per leg; the steps are newest first
            if hit[:2].any():  # the front pair now, the hind pair when it gets there
                self._raise((0, 1), self.time, self.time + HIGH_FOR)
                self._raise((2, 3), self.time + HIND_DELAY[0], self.time + HIND_DELAY[1])
            if hit[2:].any():
                self._raise((2, 3), self.time, self.time + HIGH_FOR)
            high = (self.time >= self.high_from) & (self.time < self.high_until)
            action[0:12:3] = np.where(high, HIGH_CLEARANCE, 0.0)
        return action

    def _raise(self, legs: tuple[int, ...], start: float, end: float) -> None:
        for leg in legs:
            if self.time >= self.high_until[leg]:  # nothing pending: a new window
                self.high_from[leg] = start
            else:
                self.high_from[leg] = min(self.high_from[leg], start)
            self.high_until[leg] = max(self.high_until[leg], end)
