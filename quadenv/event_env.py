"""``QuadImpactEventEnv`` (``QuadImpactEvents-v0``): QuadImpact-v0's robot, course and
sensors with the event-driven trot (``quadenv.events``), contact features with memory
(``quadenv.contact_features``), four comparison arms selected by one switch, and a reward
with no blind optimum (``quadenv.task.EventRewardWeights``). The shared plumbing is
``quadenv.base_env``'s; this module fills in the event gait's sub-blocks, the features and
the arms."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np

from estimator.protocol import ContactEstimate, SensorBlock
from quadenv.base_env import DEFAULT_SENSORS, QuadImpactBaseEnv
from quadenv.channel_shuffle import ChannelShuffle
from quadenv.contact_features import FeatureHistory, step_features
from quadenv.events import (
    MAX_REACH,
    N_REFLEX_PARAMS,
    EventTrot,
    ReflexParams,
    action_to_reflex_params,
)
from quadenv.ladder import next_level
from quadenv.leveling import LevelingParams, leg_offsets, level_block
from quadenv.observation import (
    CHANNELS,
    CONTACT_FEATURE_NAMES,
    DEFAULT_HISTORY,
    Channel,
    ObservationLayout,
    event_observation_layout,
)
from quadenv.randomization import DomainRandomization
from quadenv.rates import CONTROL_RATE_HZ
from quadenv.robot import TrackRecord
from quadenv.scripted import ScriptedController
from quadenv.sensors import SensorParams
from quadenv.task import (
    EVENT_REWARD_TERM_NAMES,
    EventRewardWeights,
    EventStepOutcome,
    FallLimits,
    event_reward_terms,
)
from quadenv.terrain import TerrainParams
from quadenv.trot import N_SWING_PARAMS, TrotParams, action_to_swing_params

EVENT_PERIOD_S = 0.005  # the gait reads its contact channel at least this often...
EVENT_TICKS = 5  # ...in control ticks at 1 kHz (``event_ticks``)
N_ACTIONS = 4 * (N_SWING_PARAMS + N_REFLEX_PARAMS)
CONTACT_CHANNELS = ("estimated", "true")  # the arms with a contact channel (events, features)
# The adaptive curriculum (``curriculum=True``): after an episode that crossed at least
# PROMOTE of the course the difficulty rises by LEVEL_STEP, after one that covered less
# than DEMOTE it falls (legged_gym's terrain levels, one env's own).
PROMOTE, DEMOTE, LEVEL_STEP, MIN_DIFFICULTY = 0.8, 0.3, 0.1, 0.1
# ``base_controller``: a controller under the policy, whose action the policy's is added to.
BASE_CONTROLLERS = (None, "scripted")


def event_ticks(control_hz: float) -> int:
    """Control ticks per event sub-block at ``control_hz``: ``EVENT_PERIOD_S`` rounded up
    to whole ticks, 5 at 1 kHz (5 ms), 3 at 500 Hz (6 ms)."""
    return max(1, math.ceil(control_hz * EVENT_PERIOD_S - 1e-9))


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


class QuadImpactEventEnv(QuadImpactBaseEnv):
    """QuadImpact-v0's quadruped, courses, sensors and estimator with an event-driven trot
    that reacts to contact, contact features with memory, and four comparison arms.

    ## Description
    The robot, the course, the sensors, the motor model, the estimator and the fall rules
    are QuadImpact-v0's (``QuadImpactEnv``). The trot beneath the policy is event-driven
    (``quadenv.events.EventTrot``): the clock still sets each leg's liftoff, and after
    every ``event_ticks`` control ticks (``event_ticks(control_hz)``, the fewest that span
    5 ms: 5 ticks at 1 kHz, 200 Hz; 3 ticks at 500 Hz, 6 ms) the gait reads the arm's
    contact channel and reacts: an early touchdown ends the swing at the contact, a late
    one searches down until contact, a collision in swing retracts and lifts the foot
    (reflexes the action sets). The observation carries contact features of the last
    ``history`` steps computed from the same channel (``quadenv.contact_features``), and
    the reward adds terms that leave no blind optimum (``EventRewardWeights``).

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
    currents arms the reflex entries have no effect). Out-of-range values are clipped to
    [-1, 1]; NaN or inf raises ``ValueError``.

    ## Observation Space
    ``env.unwrapped.layout`` names the blocks
    (``quadenv.observation.event_observation_layout``): orientation (2), angular velocity
    (3), q (8), dq (8), [currents (8): the ``currents`` arm], phase (2), swing flags (4),
    last action (28), then for ``estimated``/``true`` seven contact-feature blocks
    ``contact_<name>``, each ``history`` x 4 legs, newest step first. The sensor blocks are
    QuadImpact-v0's (same units and bounds); values are clipped to the bounds.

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
    QuadImpact-v0's six terms (``forward``, ``upright``, ``fall``, ``energy``,
    ``smoothness``, ``impact``; see ``QuadImpactEnv``) plus three
    (``quadenv.task.event_reward_terms``, weights ``EventRewardWeights``), each reported in
    ``info["reward_terms"]``:

    - ``clearance`` = -w_c (0.4) * sum_legs max(0, h - h_free), h the leg's commanded swing
      clearance at the step's end, h_free = 0.05 m;
    - ``stumble`` = -w_st (0.005) * sum_legs max(0, F_h - F_h,soft), F_h the foot's largest
      true horizontal contact force read at the sub-blocks' ends, F_h,soft = 30 N;
    - ``success`` = w_s (20) on the step that crosses the finish line (not if it falls).

    ## Starting State
    As QuadImpact-v0's: the robot stands at x = 0 on the flat run-up, settles for 0.2 s,
    the estimator starts with it; every step of the contact-feature history starts as one
    without contact (zero force, time since touchdown 0), and no event has fired.

    ## Episode End
    As QuadImpact-v0's: terminated on a fall (``info["fall"]``) or on crossing the finish
    line (``info["is_success"]``); truncated after 20 s simulated (``max_episode_steps``:
    834 steps at the default rate, 800 at 1 kHz). ``reset(options={"course": course})``
    runs a given course.

    ## Arguments
    ``gymnasium.make("quadenv:QuadImpactEvents-v0", **kwargs)`` with QuadImpact-v0's
    shared arguments (same meaning and checks; see ``QuadImpactEnv``) and this env's own:

    | argument | default | meaning |
    |---|---|---|
    | terrain | "mixed" | "flat", "steps", "obstacles" or "mixed" |
    | difficulty | 1.0 | in [0, 1], scales every height (0 = flat); with ``curriculum`` the start |
    | channel | "estimated" | the arm: "blind", "currents", "estimated" or "true" (table above) |
    | history | 3 | steps of contact features in the observation |
    | reflex | ``ReflexParams()`` | the event gait's reflex constants (``quadenv.events``) |
    | curriculum | False | True: the adaptive curriculum (below) |
    | shuffle_channel | False | True or "features": the shuffled-channel ablation (below) |
    | estimator | None | registered name or object; None: "momentum-hybrid" (v0's text) |
    | estimator_options | None | the named estimator's options (``estimator.registry``) |
    | estimator_preset | "calibrated" | ann-ukf's filter preset, "calibrated" or "paper" |
    | estimator_model | "body" | ann-ukf's torque model: "body" (IMU), "extended", "paper" |
    | policy_hz | None | policy rate (None: nearest 40 Hz); ticks a step: k event_ticks |
    | randomization | None | a ``DomainRandomization`` (friction, masses, k_t, noise), or None |
    | sensors | ``SensorParams()`` | the robot's sensors (QuadImpact-v0's table); None: ideal |
    | render_mode | None | "rgb_array" (TinyRenderer, headless) or "human" (GUI) |
    | render_width, render_height | 320, 240 | rgb_array image size, px |
    | course_length | 6.0 | x of the finish line, m |
    | trot, terrain_params, fall_limits | None | QuadImpact-v0's frozen dataclasses |
    | reward_weights | ``EventRewardWeights()`` | the reward's weights (an ``EventRewardWeights``) |
    | base_action | None | the zero action's meaning: 3 swing numbers per leg, or a (28,) action |
    | base_controller | None | "scripted": the policy acts on top of the scripted rules (below) |
    | leveling | False | True, a dict of ``LevelingParams`` fields or a ``LevelingParams`` (below) |
    | control_hz | 500.0 | control rate = physics rate, Hz; 1000: the rate before issue 31 |
    | estimator_calibration | None | a ``quadimpact-calibrate`` file (replaces the preset) |

    ``curriculum``: the difficulty stays (False), or (True) after each episode it rises by
    0.1 if the robot crossed 80 % of the course and falls by 0.1, to 0.1 at least, if it
    covered under 30 %; ``info["difficulty"]`` is the episode's.
    ``shuffle_channel``: an ablation for evaluating a trained policy, the channel's force
    values drawn at random from its last second, any leg, any tick, before events and
    features read them (``quadenv.channel_shuffle``); "features": the same, but only the
    contact features the policy observes read the shuffled channel, the gait's events the
    real one. It needs a contact channel ("estimated" or "true").
    ``leveling``: the IMU-driven leg-length reflex of ``quadenv.leveling`` on top of the
    gait, in any arm. Off by default: the study of issue 14 was preregistered and run
    without it.
    ``base_controller="scripted"``: a residual policy's env. Each step the scripted event
    rules (``quadenv.scripted.ScriptedController``: a heading hold in every arm, and high
    swings after a collision with a contact channel) read the observation the policy was
    given, and the gait runs clip(action + rules' action + base_action, -1, 1); the zero
    action is the scripted controller, bit for bit. A new controller every episode. The
    observation's ``last_action`` is the action the gait ran (as ever), so the policy
    sees what the rules did.

    ## Version History
    - v0: initial release. Later in v0: ``leveling``; ``shuffle_channel="features"``;
      ``control_hz`` and ``estimator_calibration`` (QuadImpact-v0's, which the env did not
      take before); QuadImpact-v0's ``impact_obs`` became ``channel``, this env's name,
      so both envs and ``TrainConfig`` name the arm alike; the class is a subclass of
      ``quadenv.base_env.QuadImpactBaseEnv``, with bit-identical episodes. Later in v0
      (issue 31): 500 Hz by default with the 500 Hz calibration, a 24 ms policy step (12
      ticks) in sub-blocks of 3 ticks, and the 20 s time limit kept by the env itself;
      ``control_hz=1000`` gives the earlier episodes bit for bit. Later in v0 (issue 32):
      any contact estimator (``estimator``), the momentum hybrid by default;
      ``estimator="ann-ukf"`` gives the earlier episodes bit for bit. Later in v0 (issue
      33): ``ladder`` and ``level``; ``base_controller``.
    """

    channels = CHANNELS
    action_size = N_ACTIONS
    action_meaning = "12 swing parameters + 16 reflex parameters"
    tick_multiple = EVENT_TICKS  # at 1 kHz; each env sets its rate's (``event_ticks``)
    reward_weights_type = EventRewardWeights
    reward_term_names = EVENT_REWARD_TERM_NAMES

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
        policy_hz: float | None = None,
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
        control_hz: float = CONTROL_RATE_HZ,
        estimator_calibration: str | None = None,
        estimator: str | Any | None = None,
        estimator_options: dict[str, Any] | None = None,
        ladder: str | None = None,
        level: int = 0,
        base_controller: str | None = None,
    ) -> None:
        if base_controller not in BASE_CONTROLLERS:
            raise ValueError(f"base_controller must be one of {BASE_CONTROLLERS} (None: the "
                             f"policy acts alone), got {base_controller!r}")
        if shuffle_channel not in (False, True, "features"):
            raise ValueError("shuffle_channel must be False, True (events and features read "
                             "the shuffled channel) or 'features' (only the features do), "
                             f"got {shuffle_channel!r}")
        if shuffle_channel and channel not in CONTACT_CHANNELS:
            raise ValueError(f"shuffle_channel needs a contact channel (channel 'estimated' or "
                             f"'true'); the {channel!r} arm has none")
        # What the hooks read, before the base builds the layout (and checks the step's
        # ticks against the sub-block's).
        self.event_ticks = self.tick_multiple = event_ticks(control_hz)
        self.history = history
        self.reflex = reflex or ReflexParams()
        self.curriculum = bool(curriculum)
        self.leveling = leveling_params(leveling)
        self.shuffle_channel = shuffle_channel if shuffle_channel == "features" else \
            bool(shuffle_channel)
        self.base_controller = base_controller
        super().__init__(
            terrain=terrain, difficulty=difficulty, channel=channel,
            estimator_preset=estimator_preset, estimator_model=estimator_model,
            policy_hz=policy_hz, randomization=randomization, sensors=sensors,
            render_mode=render_mode, render_width=render_width,
            render_height=render_height, course_length=course_length, trot=trot,
            terrain_params=terrain_params, reward_weights=reward_weights,
            fall_limits=fall_limits, control_hz=control_hz,
            estimator_calibration=estimator_calibration, base_action=base_action,
            estimator=estimator, estimator_options=estimator_options, ladder=ladder,
            level=level,
            variant_kwargs={"history": history, "reflex": reflex, "curriculum": curriculum,
                            "shuffle_channel": shuffle_channel, "leveling": leveling,
                            "base_controller": base_controller})
        self._hips: np.ndarray | None = None  # (4, 3) m, the episode's robot's
        self._leveling_offset = np.zeros(4)  # (4,) m, the reflex's last output
        self._shuffle: ChannelShuffle | None = None
        self._controller: ScriptedController | None = None  # base_controller's, per episode
        self._features = FeatureHistory(history)
        # The last step's sub-block records and estimates, joined for ``last_block`` when
        # it is read (training never reads it); None after reset (the settle block).
        self._step_blocks: tuple[list[TrackRecord], list[ContactEstimate]] | None = None
        self._joined_block: tuple[TrackRecord, ContactEstimate] | None = None

    @property
    def events_on(self) -> bool:
        return self.channel in CONTACT_CHANNELS

    @property
    def progress(self) -> float:
        """The share of the course covered so far this episode, x / finish x (what the
        curriculum reads at the next ``reset``)."""
        return float(self._x / self.course.finish_x)

    @property
    def last_block(self) -> tuple[TrackRecord | None, ContactEstimate | None]:
        """QuadImpact-v0's ``last_block``: ``(record, estimate)`` over the last step's
        ``ticks_per_step`` ticks (its sub-blocks of ``event_ticks`` joined), or the settle
        block after ``reset``; ``(None, None)`` before it. Do not modify the arrays. (As
        ``last_swing``, the swing here is the one the gait's events commanded, which can
        cut a swing short, not the clock's.)"""
        if self._step_blocks is None:
            return super().last_block
        if self._joined_block is None:
            records, estimates = self._step_blocks
            self._joined_block = (TrackRecord.concatenate(records),
                                  ContactEstimate.concatenate(estimates))
        return self._joined_block

    # ------------------------------------------------------------------ hooks

    def _make_layout(self) -> ObservationLayout:
        return event_observation_layout(self.channel, self.history, N_ACTIONS)

    def _new_gait(self, geometry) -> EventTrot:
        return EventTrot(self.trot, self.reflex, geometry, 1.0 / self.control_hz,
                         events=self.events_on)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self.curriculum and self.course is not None:
            if self.ladder is not None:  # legged_gym's levels: up on a crossing, down on a fall
                self.level = next_level(self.level, *self._last_outcome)
            else:
                self.difficulty = next_difficulty(self.difficulty, self.progress)
        return super().reset(seed=seed, options=options)

    def _on_reset(self) -> None:
        self._hips = self._robot.hip_offsets if self.leveling is not None else None
        if self.shuffle_channel:
            self._shuffle = ChannelShuffle(self.np_random)
        self._leveling_offset = np.zeros(4)
        self._features.reset(step_features(
            np.zeros((1, 4)), self.gait.reflex_params[:, 3], np.zeros((1, 4), bool),
            np.ones((1, 4)), self.reflex.collision_fraction, self.gait.touchdown_height,
            np.zeros(4)))
        self._step_arrays = self._arrays_of([(None, self._record, self._estimate, None)])
        self._step_blocks = self._joined_block = None
        self._event_counts = self.gait.take_counts()
        if self.base_controller == "scripted":
            self._controller = ScriptedController(self.layout, self.channel, self.dt,
                                                  self.trot)

    def _under_policy(self, action: np.ndarray) -> np.ndarray:
        if self._controller is None:
            return action
        return action + self._controller(self._last_obs)

    def _run_step(self, action: np.ndarray) -> dict[str, Any]:
        """The step in sub-blocks of ``event_ticks`` ticks, the gait reading the arm's
        contact channel after each."""
        robot, gait = self._robot, self.gait
        swing = action_to_swing_params(action[:12].reshape(4, N_SWING_PARAMS), self.trot)
        reflex = action_to_reflex_params(action[12:].reshape(4, N_REFLEX_PARAMS), self.reflex)
        parts, horizontal, offsets = [], np.zeros(4), None
        n = self.ticks_per_step
        # Sub-blocks of event_ticks in every arm (the same contact reads for the stumble
        # term; without a channel nothing else differs from one block); the rest of the
        # step is planned again only when an event changed the gait.
        size = self.event_ticks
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
            # foot_force: the stumble term's contact force, summed in the last tick's scan.
            record = robot.track(sub.q_des, sub.dq_des, foot_force=True)
            gait.commit(plan, begin + size, begin)
            done += size
            # Only the estimated arm needs the estimate inside the step; the others run the
            # estimator once on the whole step afterwards (for info; the same recursion).
            estimate = (self.estimator.run(record.sensor_block())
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
            foot_force = robot.foot_force()  # (4, 2) body x, z at the sub-block's end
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
        self._block_swing = arrays["swing"]
        return {"base_contact": bool(arrays["base_contact"].any()),
                "joint_work": float(arrays["joint_work"]),
                "peak_foot_force": arrays["foot_normal"].max(axis=0),
                "clearance": gait.swing_params[:, 0], "peak_horizontal_force": horizontal}

    def _make_outcome(self, reached: bool, **fields) -> EventStepOutcome:
        return EventStepOutcome(**fields, success=reached)

    def _get_rew(self, outcome: EventStepOutcome, fell: bool
                 ) -> tuple[float, dict[str, float]]:
        if fell and outcome.success:  # a fall on the finish line is no success
            outcome = dataclasses.replace(outcome, success=False)
        terms = event_reward_terms(outcome, fell, self.reward_weights)
        return float(sum(terms.values())), terms

    def _tick_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arrays = self._step_arrays
        return arrays["foot_normal"], arrays["leg_normal"], arrays["detected"]

    def _observe_extra(self, obs: np.ndarray) -> None:
        if self.events_on:
            for i, name in enumerate(CONTACT_FEATURE_NAMES):
                obs[self.layout[f"contact_{name}"]] = self._features.block(i)

    def _info_extra(self, info: dict[str, Any]) -> None:
        """The difficulty, the events per leg (counts in the step) and the leveling reflex's
        last foot-target offsets, (4,) m along the hip frame's z (before the reach limit;
        zeros when it is off and after reset)."""
        counts = self._event_counts
        info.update({
            "difficulty": float(self.difficulty),
            "early_touchdowns": counts.early_touchdown,
            "late_touchdowns": counts.late_touchdown,
            "collisions": counts.collision,
            "lost_contacts": counts.lost_contact,
            "leveling_offset": self._leveling_offset.copy(),
        })

    # ------------------------------------------------------------------ the step's parts

    def _channel_force(self, record: TrackRecord, estimate: ContactEstimate
                       ) -> np.ndarray | None:
        """The arm's contact channel per tick and leg (T, 4) N (before any shuffle), None
        without one."""
        if self.channel == "estimated":
            return estimate.force_magnitude
        if self.channel == "true":
            return record.leg_normal
        return None

    def _estimate_step(self, records: list[TrackRecord]) -> ContactEstimate:
        """The estimator over a step's sub-block records at once, (ticks, 4, ...)."""
        return self.estimator.run(SensorBlock.concatenate([r.sensor_block() for r in records]))

    def _arrays_of(self, parts: list, step_estimate: ContactEstimate | None = None
                   ) -> dict[str, np.ndarray]:
        """What the task, features and info read of a step's sub-blocks, over its ticks
        (the estimate per sub-block in ``parts``, or ``step_estimate`` for the step)."""
        blocks, records, estimates, forces = zip(*parts, strict=True)
        n = sum(record.q.shape[0] for record in records)
        planned = blocks[0] is not None  # None: the settle block, no gait plan

        def cat(arrays) -> np.ndarray:
            return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

        return {
            "foot_normal": cat([r.foot_normal for r in records]),
            "leg_normal": cat([r.leg_normal for r in records]),
            "base_contact": cat([r.base_contact for r in records]),
            # Summed per sub-block, then over them (the order of the sums is the episode's).
            "joint_work": sum(float(np.abs(r.applied_torque * r.true_dq).sum())
                              for r in records) / self.control_hz,
            "detected": (cat([e.detected for e in estimates]) if estimates[0] is not None
                         else step_estimate.detected),
            "swing": cat([b.swing for b in blocks]) if planned else np.zeros((n, 4), bool),
            "swing_fraction": (cat([b.swing_fraction for b in blocks]) if planned
                               else np.ones((n, 4))),
            "force": cat(forces) if forces[0] is not None else np.zeros((n, 4)),
        }
