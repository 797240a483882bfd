"""``QuadImpactEventEnv`` (``QuadImpactEvents-v0``): QuadImpact-v0's robot, course and
sensors with the event-driven trot (``quadenv.events``), contact features with memory
(``quadenv.contact_features``), four comparison arms selected by one switch, and a reward
with no blind optimum (``quadenv.task.EventRewardWeights``)."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from estimator.pipeline import ImpactResult
from quadenv.channel_shuffle import ChannelShuffle
from quadenv.contact_features import FeatureHistory, step_features
from quadenv.env import (
    CONTACT_THRESHOLD,
    DEFAULT_SENSORS,
    QuadImpactEnv,
    _course_option,
    base_action_vector,
    checked_action,
    finite_or_diverged,
)
from quadenv.events import (
    MAX_REACH,
    N_REFLEX_PARAMS,
    EventTrot,
    ReflexParams,
    action_to_reflex_params,
)
from quadenv.leveling import LevelingParams, leg_offsets, level_block
from quadenv.observation import (
    CHANNELS,
    CONTACT_FEATURE_NAMES,
    DEFAULT_HISTORY,
    Channel,
    event_observation_layout,
)
from quadenv.randomization import DomainRandomization
from quadenv.robot import TrackRecord
from quadenv.sensors import SensorParams
from quadenv.task import (
    EVENT_REWARD_TERM_NAMES,
    EventRewardWeights,
    EventStepOutcome,
    FallLimits,
    event_reward_terms,
    fall_reason,
)
from quadenv.terrain import TerrainParams
from quadenv.trot import N_SWING_PARAMS, TrotParams, action_to_swing_params

EVENT_TICKS = 5  # control ticks per event sub-block: the gait reacts at 200 Hz
N_ACTIONS = 4 * (N_SWING_PARAMS + N_REFLEX_PARAMS)
# The adaptive curriculum (``curriculum=True``): after an episode that crossed at least
# PROMOTE of the course the difficulty rises by LEVEL_STEP, after one that covered less
# than DEMOTE it falls (legged_gym's terrain levels, one env's own).
PROMOTE, DEMOTE, LEVEL_STEP, MIN_DIFFICULTY = 0.8, 0.3, 0.1, 0.1


def leveling_params(leveling: LevelingParams | dict | bool) -> LevelingParams | None:
    """The env's ``leveling`` argument as gains: False/None off, True the defaults, a dict
    of ``LevelingParams`` fields (a JSON config's form) or a ``LevelingParams``."""
    if leveling is None or leveling is False:
        return None
    if leveling is True:
        return LevelingParams()
    if isinstance(leveling, LevelingParams):
        return leveling
    if isinstance(leveling, dict):
        try:
            return LevelingParams(**leveling)
        except TypeError as error:
            raise ValueError(f"leveling dict: {error}; its fields are pitch_gain, roll_gain, "
                             "rate_time and limit") from None
    raise TypeError(f"leveling must be a bool, a dict or a LevelingParams, got "
                    f"{type(leveling).__name__}")


def next_difficulty(difficulty: float, progress: float) -> float:
    """The curriculum's next difficulty after an episode that covered ``progress`` (the
    share of the course, final x / finish x)."""
    if progress >= PROMOTE:
        return min(1.0, difficulty + LEVEL_STEP)
    if progress < DEMOTE:
        return max(MIN_DIFFICULTY, difficulty - LEVEL_STEP)
    return difficulty


class QuadImpactEventEnv(QuadImpactEnv):
    """The v0 env (see ``QuadImpactEnv``: robot, course, sensors, estimator, fall rules)
    with contact events, contact features and comparison arms.

    ## Arms (``channel``)
    | channel | contact channel (events + features) | raw motor currents observed |
    |---|---|---|
    | ``blind`` | none: the clock's trot, no features | no |
    | ``currents`` | none | yes |
    | ``estimated`` | the estimator's foot force magnitude per tick | no |
    | ``true`` | PyBullet's normal force on any link of the leg (privileged) | no |

    The estimator runs in every arm (``info`` has its output), and every arm has the same
    action space.

    ## Action Space
    ``Box(-1, 1, (28,), float32)``: indices 0-11 are QuadImpact-v0's (per leg clearance,
    step length, touchdown offset; ``QuadImpactEnv``), 12-27 the reflex parameters, per leg
    (FL, FR, HL, HR) four numbers, piecewise linear like QuadImpact-v0's (0 = default;
    ``quadenv.events``):

    | index | quantity (leg = (index - 12) // 4) | low | default | high | unit |
    |---|---|---|---|---|---|
    | 12 + 4 leg + 0 | lift: extra apex height of a collision's new swing | 0 | 0.04 | 0.10 | m |
    | 12 + 4 leg + 1 | retraction: the target's step back at a collision | 0 | 0.03 | 0.08 | m |
    | 12 + 4 leg + 2 | extension: how much later it may end the swing | 0 | 0.04 | 0.08 | s |
    | 12 + 4 leg + 3 | trigger: channel force counted as contact | 5 | 25 | 100 | N |

    The zero action is the nominal trot with the default reflexes (in the blind and
    currents arms the reflex entries have no effect).

    ## Observation Space
    ``env.unwrapped.layout`` names the blocks (``quadenv.observation.event_observation_
    layout``): orientation (2), angular velocity (3), q (8), dq (8), [currents (8): the
    ``currents`` arm], phase (2), swing flags (4), last action (28), then for
    ``estimated``/``true`` seven contact-feature blocks ``contact_<name>``, each ``history``
    x 4 legs, newest step first:

    | feature | meaning | unit |
    |---|---|---|
    | peak_force | the channel's peak force magnitude over the step's ticks | N |
    | contact_fraction | share of the step's ticks at or above the leg's trigger | - |
    | first_contact | first contact tick / ticks per step (1 if none) | - |
    | unexpected_contact | contact in swing before ``collision_fraction`` (a collision) | 0/1 |
    | missing_contact | a commanded stance tick without contact | 0/1 |
    | touchdown_height | last touchdown's height (kinematics, pitch-corrected) + stance depth | m |
    | time_since_touchdown | time since it, clipped at 2 s | s |

    Sizes at ``history=3``: blind 55, currents 63, estimated and true 139.

    ## Rewards
    QuadImpact-v0's six terms plus ``clearance``, ``stumble`` and ``success``
    (``quadenv.task.event_reward_terms``, weights ``EventRewardWeights``).

    ## Arguments
    QuadImpact-v0's (``QuadImpactEnv``) except ``impact_obs``, plus ``channel`` (default
    ``"estimated"``), ``history`` (steps of contact features, 3), ``reflex``
    (``ReflexParams``) and ``curriculum`` (False: the difficulty stays; True: after each
    episode it rises by 0.1 if the robot crossed 80 % of the course, falls by 0.1, to 0.1 at
    least, if it covered under 30 %; ``info["difficulty"]`` is the episode's) and
    ``shuffle_channel`` (False; True: an ablation for evaluating a trained policy, the
    channel's force values drawn at random from its last second, any leg, any tick,
    before events and features read them: ``quadenv.channel_shuffle``; "features": the
    same, but only the contact features the policy observes read the shuffled channel,
    the gait's events the real one). ``base_action``
    as QuadImpact-v0's (3 swing numbers for every leg, or a whole (28,) action).
    ``leveling`` (False; True, a dict of ``LevelingParams`` fields or a ``LevelingParams``):
    the IMU-driven leg-length reflex of ``quadenv.leveling`` on top of the gait, in any arm.
    Off by default: the study of issue 14 was preregistered and run without it.
    """

    def __init__(
        self,
        terrain: str = "mixed",
        difficulty: float = 1.0,
        channel: Channel = "estimated",
        history: int = DEFAULT_HISTORY,
        reflex: ReflexParams | None = None,
        curriculum: bool = False,
        shuffle_channel: bool | Literal["features"] = False,
        estimator_preset: Literal["calibrated", "paper"] = "calibrated",
        estimator_model: str = "body",
        policy_hz: float = 40.0,
        randomization: DomainRandomization | None = None,
        sensors: SensorParams | None = DEFAULT_SENSORS,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        course_length: float = 6.0,
        trot: TrotParams | None = None,
        terrain_params: TerrainParams | None = None,
        reward_weights: EventRewardWeights | None = None,
        fall_limits: FallLimits | None = None,
        base_action: tuple[float, ...] | None = None,
        leveling: LevelingParams | dict | bool = False,
    ) -> None:
        if channel not in CHANNELS:
            raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
        if reward_weights is not None and not isinstance(reward_weights, EventRewardWeights):
            raise TypeError("QuadImpactEvents-v0 takes an EventRewardWeights as "
                            f"reward_weights, got {type(reward_weights).__name__}")
        super().__init__(
            terrain=terrain, difficulty=difficulty, impact_obs="none",
            estimator_preset=estimator_preset, estimator_model=estimator_model,
            policy_hz=policy_hz, randomization=randomization, sensors=sensors,
            render_mode=render_mode, render_width=render_width, render_height=render_height,
            course_length=course_length, trot=trot, terrain_params=terrain_params,
            reward_weights=reward_weights or EventRewardWeights(), fall_limits=fall_limits)
        EzPickle.__init__(
            self, terrain=terrain, difficulty=difficulty, channel=channel, history=history,
            reflex=reflex, curriculum=curriculum, shuffle_channel=shuffle_channel,
            estimator_preset=estimator_preset,
            estimator_model=estimator_model, policy_hz=policy_hz, randomization=randomization,
            sensors=sensors, render_mode=render_mode, render_width=render_width,
            render_height=render_height, course_length=course_length, trot=trot,
            terrain_params=terrain_params, reward_weights=reward_weights,
            fall_limits=fall_limits, base_action=base_action, leveling=leveling)
        if self.ticks_per_step % EVENT_TICKS:
            raise ValueError(f"policy_hz must give a multiple of {EVENT_TICKS} control ticks "
                             f"per step (e.g. 40 Hz: 25), got {self.ticks_per_step}")
        self.channel = channel
        self.history = history
        self.reflex = reflex or ReflexParams()
        self.curriculum = bool(curriculum)
        self.leveling = leveling_params(leveling)
        self._hips: np.ndarray | None = None  # (4, 3) m, the episode's robot's
        self._leveling_offset = np.zeros(4)  # (4,) m, the reflex's last output
        if shuffle_channel not in (False, True, "features"):
            raise ValueError("shuffle_channel must be False, True (events and features read "
                             "the shuffled channel) or 'features' (only the features do), "
                             f"got {shuffle_channel!r}")
        if shuffle_channel and not self.events_on:
            raise ValueError(f"shuffle_channel needs a contact channel (channel 'estimated' or "
                             f"'true'); the {channel!r} arm has none")
        self.shuffle_channel = shuffle_channel if shuffle_channel == "features" else \
            bool(shuffle_channel)
        self._shuffle: ChannelShuffle | None = None
        self.layout = event_observation_layout(channel, history, N_ACTIONS)
        self.action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)
        self._base_action = base_action_vector(base_action, self.action_space.shape)
        low, high = self.layout.bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        self._features = FeatureHistory(history)
        self._progress: float | None = None  # the last episode's share of the course
        # The last step's sub-block records and estimates, joined for ``last_block`` when
        # it is read (training never reads it); None after reset (the settle block).
        self._step_blocks: tuple[list[TrackRecord], list[ImpactResult]] | None = None
        self._joined_block: tuple[TrackRecord, ImpactResult] | None = None

    @property
    def events_on(self) -> bool:
        return self.channel in ("estimated", "true")

    def _new_gait(self, geometry) -> EventTrot:
        return EventTrot(self.trot, self.reflex, geometry, 1.0 / self.control_hz,
                         events=self.events_on)

    # ------------------------------------------------------------------ reset / step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self.curriculum and self._progress is not None:
            self.difficulty = next_difficulty(self.difficulty, self._progress)
        super(QuadImpactEnv, self).reset(seed=seed)
        self._start_episode(_course_option(options))
        self._hips = self._robot.hip_offsets if self.leveling is not None else None
        if self.shuffle_channel:
            self._shuffle = ChannelShuffle(self.np_random)
        self._action = np.zeros(N_ACTIONS)
        self._leveling_offset = np.zeros(4)
        self._features.reset(step_features(
            np.zeros((1, 4)), self.gait.reflex_params[:, 3], np.zeros((1, 4), bool),
            np.ones((1, 4)), self.reflex.collision_fraction, self.gait.touchdown_height,
            np.zeros(4)))
        self._step_arrays = self._arrays_of([(None, self._record, self._estimate, None)])
        self._step_blocks = self._joined_block = None
        self._event_counts = self.gait.take_counts()
        self._progress = 0.0
        return self._first_observation(EVENT_REWARD_TERM_NAMES)

    def step(self, action: np.ndarray):
        if self._robot is None:
            raise RuntimeError("call reset() before step()")
        action = self.applied_action(checked_action(
            action, self.action_space.shape, "12 swing parameters + 16 reflex parameters"))
        robot, gait = self._robot, self.gait
        swing = action_to_swing_params(action[:12].reshape(4, N_SWING_PARAMS), self.trot)
        reflex = action_to_reflex_params(action[12:].reshape(4, N_REFLEX_PARAMS), self.reflex)
        parts, horizontal, offsets = [], np.zeros(4), None
        n = self.ticks_per_step
        # Sub-blocks of EVENT_TICKS in every arm (the same contact reads for the stumble
        # term; without a channel nothing else differs from one block); the rest of the
        # step is planned again only when an event changed the gait.
        size = EVENT_TICKS
        plan, planned_at, done = gait.plan(swing, reflex, n), 0, 0
        while done < n:
            begin = done - planned_at
            sub = plan.ticks(begin, begin + size)
            if self.leveling is not None:
                # From the IMU's last reading (the previous sub-block's last tick).
                last = parts[-1][1] if parts else self._record
                offsets = leg_offsets(last.attitude[-1], last.imu_gyro[-1], self._hips,
                                      self.leveling)
                sub = level_block(sub, offsets, gait.geometry, MAX_REACH)
            record = robot.track(sub.q_des, sub.dq_des)
            gait.commit(plan, begin + size, begin)
            done += size
            # Only the estimated arm needs the estimate inside the step; the others run the
            # estimator once on the whole step afterwards (for info; the same recursion).
            estimate = (self._estimator.run(*record.estimator_inputs(),
                                            self._body_features(record))
                        if self.channel == "estimated" else None)
            force = self._channel_force(record, estimate)
            observed = self._shuffle(force) if self._shuffle is not None else force
            if self.shuffle_channel is True:
                force = observed  # the gait's events read the shuffled channel too
            if (force is not None
                    and gait.observe(sub, force, record.q[-1], float(record.attitude[-1, 1]),
                                     offsets)
                    and done < n):
                plan, planned_at = gait.plan(swing, reflex, n - done), done
            foot_force = robot.contacts(foot_force=True).foot_force  # (4, 2) body x, z
            horizontal = np.maximum(horizontal, np.abs(foot_force[:, 0]))
            parts.append((sub, record, estimate, observed))
        records = [part[1] for part in parts]
        if estimate is None:
            estimate = self._estimate_step(records)
            parts = [(sub, rec, None, f) for sub, rec, _, f in parts]
            self._step_blocks = (records, [estimate])
        else:
            self._step_blocks = (records, [part[2] for part in parts])
        self._joined_block = None
        self._record, self._estimate = record, estimate
        self._leveling_offset = np.zeros(4) if offsets is None else offsets
        arrays = self._step_arrays = self._arrays_of(parts, estimate)
        self._event_counts = gait.take_counts()
        if self.events_on:
            self._features.push(step_features(
                arrays["force"], gait.reflex_params[:, 3], arrays["swing"],
                arrays["swing_fraction"], self.reflex.collision_fraction,
                gait.touchdown_height, gait.time - gait.touchdown_time))
        self._swing = arrays["swing"][-1]
        position, rpy, _, _ = robot.base_state()
        success_x = position[0] >= self.course.finish_x
        outcome = EventStepOutcome(
            progress=float(position[0] - self._x), step_time=self.dt, roll=float(rpy[0]),
            pitch=float(rpy[1]),
            body_height=float(position[2] - self.course.height_at(position[0])),
            base_contact=bool(arrays["base_contact"].any()),
            joint_work=float(arrays["joint_work"]), action=action,
            previous_action=self._action, peak_foot_force=arrays["foot_normal"].max(axis=0),
            clearance=gait.swing_params[:, 0], peak_horizontal_force=horizontal,
            success=bool(success_x))
        self._x = float(position[0])
        self._progress = self._x / self.course.finish_x
        fall = fall_reason(outcome, self.fall_limits)
        success = fall is None and success_x
        if fall is not None and success_x:
            outcome = dataclasses.replace(outcome, success=False)
        terms = event_reward_terms(outcome, fall is not None, self.reward_weights)
        reward = float(sum(terms.values()))
        self._action = action
        obs = self._observation()
        obs, reward, fall, terms = finite_or_diverged(obs, reward, fall, terms)
        info = self._info(record)
        info.update(reward_terms=terms, is_success=bool(success), fall=fall or "",
                    joint_work=outcome.joint_work)
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(fall is not None or success), False, info

    @property
    def last_block(self) -> tuple[TrackRecord | None, ImpactResult | None]:
        """QuadImpact-v0's ``last_block``: ``(record, estimate)`` over the last step's
        ``ticks_per_step`` ticks (its sub-blocks of ``EVENT_TICKS`` joined), or the settle
        block after ``reset``; ``(None, None)`` before it. Do not modify the arrays."""
        if self._step_blocks is None:
            return self._record, self._estimate
        if self._joined_block is None:
            records, estimates = self._step_blocks
            self._joined_block = (TrackRecord.concatenate(records),
                                  ImpactResult.concatenate(estimates))
        return self._joined_block

    @property
    def last_swing(self) -> np.ndarray | None:
        """As ``QuadImpactEnv.last_swing``; here the gait's events can cut a swing short, so
        the swing is the one commanded, not the clock's."""
        return None if self._record is None else self._step_arrays["swing"].copy()

    def _channel_force(self, record: TrackRecord, estimate: ImpactResult
                       ) -> np.ndarray | None:
        """The arm's contact channel per tick and leg (T, 4) N (before any shuffle), None
        without one."""
        if self.channel == "estimated":
            return estimate.force_magnitude
        if self.channel == "true":
            return record.leg_normal
        return None

    def _estimate_step(self, records: list[TrackRecord]) -> ImpactResult:
        """The estimator over a step's sub-block records at once, (ticks, 4, ...)."""
        q, dq, current = (np.concatenate(parts) for parts in
                          zip(*(r.estimator_inputs() for r in records), strict=True))
        body = None
        if self._estimator.n_body:
            body = self._body_stream(np.concatenate([r.imu_gyro for r in records]),
                                     np.concatenate([r.imu_accel for r in records]))
        return self._estimator.run(q, dq, current, body)

    def _arrays_of(self, parts: list, step_estimate: ImpactResult | None = None
                   ) -> dict[str, np.ndarray]:
        """What the task, features and info read of a step's sub-blocks, over its ticks
        (the estimate per sub-block in ``parts``, or ``step_estimate`` for the step)."""
        def cat(get):
            return np.concatenate([get(*part) for part in parts])

        n = sum(part[1].q.shape[0] for part in parts)
        none = np.zeros((n, 4))
        return {
            "foot_normal": cat(lambda b, r, e, f: r.foot_normal),
            "leg_normal": cat(lambda b, r, e, f: r.leg_normal),
            "base_contact": cat(lambda b, r, e, f: r.base_contact),
            "joint_work": sum(float(np.abs(r.applied_torque * r.true_dq).sum())
                              for _, r, _, _ in parts) / self.control_hz,
            "detected": (cat(lambda b, r, e, f: e.detected) if parts[0][2] is not None
                         else step_estimate.detected),
            "swing": (cat(lambda b, r, e, f: b.swing) if parts[0][0] is not None
                      else np.zeros((n, 4), bool)),
            "swing_fraction": (cat(lambda b, r, e, f: b.swing_fraction)
                               if parts[0][0] is not None else np.ones((n, 4))),
            "force": cat(lambda b, r, e, f: f) if parts[0][3] is not None else none,
        }

    # ------------------------------------------------------------------ observation / info

    def _observation(self) -> np.ndarray:
        record, layout = self._record, self.layout
        phase = self.gait.phase()
        obs = np.empty(layout.size)
        obs[layout["orientation"]] = record.attitude[-1]
        obs[layout["angular_velocity"]] = record.imu_gyro[-1]
        obs[layout["q"]] = record.q[-1].ravel()
        obs[layout["dq"]] = record.dq[-1].ravel()
        if "current" in layout:
            obs[layout["current"]] = record.measured_current[-1].ravel()
        obs[layout["phase"]] = (np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase))
        obs[layout["swing"]] = self._swing
        obs[layout["last_action"]] = self._action
        if self.events_on:
            for i, name in enumerate(CONTACT_FEATURE_NAMES):
                obs[layout[f"contact_{name}"]] = self._features.block(i)
        return np.clip(obs, self._obs_low, self._obs_high).astype(np.float32)

    def _info(self, record) -> dict[str, Any]:
        """QuadImpact-v0's diagnostics over the step's ticks, plus the difficulty, the events
        per leg (counts in the step), the true contact on any link of each leg and the
        leveling reflex's last foot-target offsets, (4,) m along the hip frame's z (before
        the reach limit; zeros when it is off and after reset)."""
        n, arrays = self.ticks_per_step, self._step_arrays
        counts = self._event_counts
        foot = arrays["foot_normal"][-n:]
        return {
            "x_position": float(self._x),
            "swing": self._swing.copy(),
            "true_normal_force": foot.max(axis=0),
            "true_contact_ticks": foot >= CONTACT_THRESHOLD,
            "true_leg_contact_ticks": arrays["leg_normal"][-n:] >= CONTACT_THRESHOLD,
            "true_leg_normal_force": arrays["leg_normal"][-n:].max(axis=0),
            "estimated_force": self._estimate.force[-1].copy(),
            "estimated_detected": self._estimate.detected[-1].copy(),
            "estimated_contact_ticks": arrays["detected"][-n:].copy(),
            "difficulty": float(self.difficulty),
            "early_touchdowns": counts.early_touchdown,
            "late_touchdowns": counts.late_touchdown,
            "collisions": counts.collision,
            "lost_contacts": counts.lost_contact,
            "leveling_offset": self._leveling_offset.copy(),
        }
