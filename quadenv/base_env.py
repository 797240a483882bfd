"""``QuadImpactBaseEnv``: what every QuadImpact env shares, once. The scene and the robot
with its sensors, the course, the settle, the sensor-free impact estimator, the step's
skeleton (checked action -> the variant's control blocks -> outcome -> fall -> success ->
reward -> observation -> info), rendering and pickling. A variant (``quadenv.env``'s
QuadImpact-v0, ``quadenv.event_env``'s QuadImpactEvents-v0) is a subclass that fills in the
named hooks below and calls ``super()``, as Gymnasium's envs fill in ``MujocoEnv``.

Hooks (class attributes and methods a variant overrides):

| hook | default | what it says |
|---|---|---|
| ``channels`` | - | the valid values of ``channel``, the observation arm |
| ``action_size``, ``action_meaning`` | - | the action's length and what its entries are |
| ``tick_multiple`` | 1 | a step's control ticks must be a multiple of it |
| ``reward_weights_type`` | ``RewardWeights`` | the reward's weights (default and type check) |
| ``reward_term_names`` | ``REWARD_TERM_NAMES`` | the keys of ``info["reward_terms"]`` |
| ``_make_layout()`` | - | the observation's named layout (``quadenv.observation``) |
| ``_new_gait(geometry)`` | ``TrotGenerator`` | the gait under the policy, new each episode |
| ``_on_reset()`` | nothing | the variant's state once the robot has settled |
| ``_run_step(action)`` | - | runs the step's control ticks; returns the outcome's fields |
| ``_make_outcome(reached, **fields)`` | ``StepOutcome`` | the step's outcome for task and reward |
| ``_get_rew(outcome, fell)`` | ``reward_terms`` | (reward, its terms) |
| ``_tick_arrays()`` | the last block's | (T, 4) foot normal force and detection flags of the step |
| ``_observe_extra(obs)`` | nothing | fills the variant's observation blocks |
| ``_info_extra(info)`` | nothing | adds the variant's diagnostics |
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from estimator.protocol import ContactEstimate, EstimatorOptionsError, RobotDescription
from estimator.registry import (
    PAPER_ESTIMATOR,
    CheckedEstimator,
    default_estimator,
    make_estimator,
)
from quadenv.bullet import pybullet
from quadenv.ladder import LADDER_KINDS, check_kind, check_level, ladder_course
from quadenv.observation import ObservationLayout
from quadenv.randomization import DomainRandomization, EpisodePhysics, sample_physics
from quadenv.rates import CONTROL_RATE_HZ, default_ticks_per_step, episode_steps
from quadenv.robot import Quadruped, Scene, TrackRecord
from quadenv.sensors import SensorParams
from quadenv.task import (
    CONTACT_THRESHOLD,
    REWARD_TERM_NAMES,
    FallLimits,
    RewardWeights,
    StepOutcome,
    fall_reason,
    reward_terms,
)
from quadenv.terrain import TERRAIN_KINDS, Course, TerrainParams, build_course, generate_course
from quadenv.trot import TrotGenerator, TrotParams

FOOT_RADIUS = 0.02  # m, the URDF's sphere foot
SETTLE_TIME = 0.2  # s of standing before the first observation
DEFAULT_SENSORS = SensorParams()  # the robot's sensors unless told otherwise


def _display_available() -> bool:
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def checked_action(action: np.ndarray, shape: tuple[int, ...], meaning: str) -> np.ndarray:
    """``action`` as float, clipped to [-1, 1]; ValueError for a wrong shape (``meaning``
    says what the entries are) or NaN/inf."""
    action = np.asarray(action, dtype=float)
    if action.shape != shape:
        raise ValueError(f"action must have shape {shape} = {meaning}, got {action.shape}")
    if not np.all(np.isfinite(action)):
        raise ValueError(f"action contains NaN or inf: {action}")
    return np.clip(action, -1.0, 1.0)


def base_action_vector(base_action, shape: tuple[int, ...]) -> np.ndarray | None:
    """``base_action`` as an action of ``shape``: None, a full action, or three numbers
    (clearance, step length, touchdown offset) for every leg's swing, the rest 0. Checked:
    finite and in [-1, 1]."""
    if base_action is None:
        return None
    base = np.asarray(base_action, dtype=float)
    if base.shape == (3,):
        base = np.concatenate([np.tile(base, 4), np.zeros(shape[0] - 12)])
    if base.shape != shape:
        raise ValueError(f"base_action must be None, 3 swing numbers (clearance, step length, "
                         f"touchdown offset) or a whole action {shape}, got shape {base.shape}")
    if not np.all(np.isfinite(base)) or np.abs(base).max() > 1.0:
        raise ValueError(f"base_action must be finite and in [-1, 1], got {base_action}")
    return base


def finite_or_diverged(obs: np.ndarray, reward: float, fall: str | None,
                       terms: dict[str, float]):
    """Never hand NaN to a learner: a non-finite observation or reward ends the episode as
    a fall ``"diverged"``, with zeros in its place and a warning. Returns (obs, reward,
    fall, terms)."""
    if np.all(np.isfinite(obs)) and np.isfinite(reward):
        return obs, reward, fall, terms
    warnings.warn("the simulation diverged (non-finite state); episode terminated",
                  RuntimeWarning, stacklevel=3)
    return (np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0), 0.0, "diverged",
            dict.fromkeys(terms, 0.0))


RESET_OPTIONS = ("course", "level")


def course_option(options: dict[str, Any] | None) -> Course | None:
    """``reset(options={"course": Course})``: run that course instead of a random one
    (``"level"``, a ladder env's, is read by ``reset``). Any other key is refused, with the
    valid ones listed (a misspelt option would otherwise be ignored silently)."""
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"reset's options must be a dict or None, got "
                        f"{type(options).__name__}")
    unknown = sorted(set(options or {}) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; the envs take {RESET_OPTIONS}")
    course = (options or {}).get("course")
    if course is not None and not isinstance(course, Course):
        raise TypeError(f"options['course'] must be a quadenv.terrain.Course, got "
                        f"{type(course).__name__}")
    return course


def env_estimator(
    estimator: str | Any | None, options: dict[str, Any] | None, control_hz: float,
    with_std: bool, model: str = "body", preset: str = "calibrated",
    calibration: str | None = None,
) -> CheckedEstimator:
    """The env's contact estimator: ``estimator`` by registered name (``estimator.registry``)
    with its ``options``, or an object that follows ``estimator.protocol``. None: the
    default at the rate (``estimator.registry.default_estimator``), or the ``ann-ukf`` when
    one of the envs' older arguments is given (``estimator_model``, ``estimator_preset`` and
    ``estimator_calibration`` are its options ``model``, ``preset`` and ``calibration``).
    ``with_std``: the observation needs ``force_std`` (a named estimator gets the option
    ``with_std=True``)."""
    legacy = {key: value for key, value, default in (
        ("model", model, "body"), ("preset", preset, "calibrated"),
        ("calibration", calibration, None)) if value != default}
    options = dict(options or {})
    if estimator is None:
        estimator = PAPER_ESTIMATOR if legacy else default_estimator(control_hz)
    if estimator == PAPER_ESTIMATOR:
        clash = sorted(set(legacy) & set(options))
        if clash:
            raise ValueError(f"give the ann-ukf's {clash} once: in estimator_options or as "
                             f"estimator_{clash[0]}, not both")
        options = {**legacy, **options}
    elif legacy:
        raise ValueError(f"estimator_model, estimator_preset and estimator_calibration are "
                         f"the ann-ukf's options; estimator {estimator!r} takes its own "
                         f"through estimator_options (got {sorted(legacy)})")
    if with_std and isinstance(estimator, str):
        options["with_std"] = True
    try:
        checked = make_estimator(estimator, control_hz, options or None)
    except EstimatorOptionsError as error:
        if not with_std:
            raise
        raise ValueError(f"channel 'estimated_with_std' needs an estimator with force_std; "
                         f"estimator {estimator!r} has none (use channel 'estimated'): "
                         f"{error}") from error
    if with_std and not checked.has_std:
        raise ValueError(f"channel 'estimated_with_std' needs an estimator with force_std; "
                         f"estimator {checked.name!r} has none (use channel 'estimated')")
    return checked


class QuadImpactBaseEnv(gym.Env, EzPickle):
    """The plumbing of the QuadImpact envs; not registered, use a variant
    (``QuadImpactEnv``, ``QuadImpactEventEnv``, whose docstrings are the manuals).

    The shared arguments (terrain, difficulty, channel, estimator_preset, estimator_model,
    policy_hz, randomization, sensors, render_mode, render_width, render_height,
    course_length, trot, terrain_params, reward_weights, fall_limits, control_hz,
    estimator_calibration, base_action, estimator, estimator_options) mean the same in every
    variant; a variant sets the attributes its hooks read before calling ``__init__`` and
    hands its own arguments in ``variant_kwargs``, so ``EzPickle`` records the whole call
    once.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 40}
    channels: ClassVar[tuple[str, ...]]
    action_size: ClassVar[int]
    action_meaning: ClassVar[str]
    tick_multiple: ClassVar[int] = 1
    reward_weights_type: ClassVar[type[RewardWeights]] = RewardWeights
    reward_term_names: ClassVar[tuple[str, ...]] = REWARD_TERM_NAMES

    def __init__(
        self,
        terrain: str = "mixed",
        difficulty: float = 1.0,
        channel: str = "estimated",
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
        reward_weights: RewardWeights | None = None,
        fall_limits: FallLimits | None = None,
        control_hz: float = CONTROL_RATE_HZ,
        estimator_calibration: str | None = None,
        base_action: tuple[float, ...] | None = None,
        estimator: str | Any | None = None,
        estimator_options: dict[str, Any] | None = None,
        ladder: str | None = None,
        level: int = 0,
        variant_kwargs: dict[str, Any] | None = None,
    ) -> None:
        EzPickle.__init__(
            self, terrain=terrain, difficulty=difficulty, channel=channel,
            estimator_preset=estimator_preset, estimator_model=estimator_model,
            policy_hz=policy_hz, randomization=randomization, sensors=sensors,
            render_mode=render_mode, render_width=render_width,
            render_height=render_height, course_length=course_length, trot=trot,
            terrain_params=terrain_params, reward_weights=reward_weights,
            fall_limits=fall_limits, control_hz=control_hz,
            estimator_calibration=estimator_calibration, base_action=base_action,
            estimator=estimator, estimator_options=estimator_options, ladder=ladder,
            level=level, **(variant_kwargs or {}))
        if ladder is not None:
            check_kind(ladder)
            check_level(level)
        if terrain not in TERRAIN_KINDS:
            raise ValueError(f"terrain must be one of {TERRAIN_KINDS}, got {terrain!r}")
        if not 0.0 <= difficulty <= 1.0:
            raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
        if channel not in self.channels:
            raise ValueError(f"channel must be one of {self.channels}, got {channel!r}")
        if randomization is not None and not isinstance(randomization, DomainRandomization):
            raise TypeError(f"randomization must be a DomainRandomization or None, got "
                            f"{type(randomization).__name__}")
        if sensors is not None and not isinstance(sensors, SensorParams):
            raise TypeError(f"sensors must be a SensorParams or None, got "
                            f"{type(sensors).__name__}")
        if reward_weights is not None and not isinstance(reward_weights,
                                                         self.reward_weights_type):
            raise TypeError(f"{type(self).__name__} takes a "
                            f"{self.reward_weights_type.__name__} as reward_weights, got "
                            f"{type(reward_weights).__name__}")
        if not 100.0 <= control_hz <= 2000.0:
            raise ValueError(f"control_hz must be in [100, 2000] Hz (one physics step per "
                             f"control tick), got {control_hz}")
        if policy_hz is None:
            policy_hz = control_hz / default_ticks_per_step(control_hz, self.tick_multiple)
        ticks = control_hz / policy_hz if policy_hz > 0 else 0.0
        if not (abs(ticks - round(ticks)) < 1e-9 and 10 <= round(ticks)):
            raise ValueError(f"policy_hz must divide control_hz = {control_hz:g} Hz into an "
                             f"integer >= 10 ticks (at 500 Hz e.g. 25 or 50; None: the rate "
                             f"nearest 40 Hz), got {policy_hz}")
        if round(ticks) % self.tick_multiple:
            raise ValueError(f"policy_hz must give a multiple of {self.tick_multiple} control "
                             f"ticks per step at {control_hz:g} Hz (None: the rate nearest "
                             f"40 Hz that does), got {round(ticks)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got "
                             f"{render_mode!r}")
        self.terrain = terrain
        self.difficulty = float(difficulty)
        # The terrain ladder (quadenv.ladder): its kind, and the next episode's level.
        self.ladder = ladder
        self.level = int(level)
        self._last_outcome = (False, False)  # the last episode: (crossed, fell)
        self.channel = channel
        self.render_mode = render_mode
        self.render_size = (int(render_width), int(render_height))
        self.ticks_per_step = int(round(ticks))
        self.control_hz = float(control_hz)
        self.dt = self.ticks_per_step / self.control_hz
        self.policy_hz = self.control_hz / self.ticks_per_step
        # The env's own time limit, so that it holds at any rate: 800 steps at 40 Hz.
        self.max_episode_steps = episode_steps(self.dt)
        self.metadata = {**self.metadata, "render_fps": self.policy_hz}
        self.trot = trot or TrotParams()
        base_terrain = terrain_params or TerrainParams()
        self.terrain_params = TerrainParams(**{**vars(base_terrain), "length": course_length})
        self.reward_weights = reward_weights or self.reward_weights_type()
        self.fall_limits = fall_limits or FallLimits()
        self.randomization = randomization
        self.sensors = sensors
        self.layout: ObservationLayout = self._make_layout()
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_size,), np.float32)
        self._base_action = base_action_vector(base_action, self.action_space.shape)
        low, high = self.layout.bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        if render_mode == "human" and not _display_available():
            raise RuntimeError("render_mode='human' opens PyBullet's GUI and needs a display "
                               "(DISPLAY is unset); use render_mode='rgb_array' headless")
        self.scene = Scene(time_step=1.0 / self.control_hz, gui=render_mode == "human")
        self.estimator_model = estimator_model
        self.estimator = env_estimator(
            estimator, estimator_options, self.control_hz,
            with_std=channel == "estimated_with_std", model=estimator_model,
            preset=estimator_preset, calibration=estimator_calibration)
        self._robot: Quadruped | None = None
        self._record: TrackRecord | None = None  # the last block's, leading axis = tick
        self._last_obs: np.ndarray | None = None  # the last observation returned
        self._estimate: ContactEstimate | None = None  # the last block's, leading axis = tick
        self.course: Course | None = None
        self.physics = EpisodePhysics()  # this episode's constants (drawn at reset)
        self._last_frame_time = 0.0

    def __getstate__(self) -> dict[str, Any]:
        # EzPickle rebuilds the env from its arguments; the spec that gym.make attached (and
        # the wrappers read: max_episode_steps, id) travels with them.
        return {**EzPickle.__getstate__(self), "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        spec = state.pop("spec", None)
        EzPickle.__setstate__(self, state)
        self.spec = spec

    def applied_action(self, action: np.ndarray) -> np.ndarray:
        """The action the gait runs: ``action`` + ``base_action``, clipped to the box."""
        if self._base_action is None:
            return action
        return np.clip(action + self._base_action, -1.0, 1.0)

    def set_difficulty(self, difficulty: float) -> None:
        """Terrain difficulty in [0, 1] from the next ``reset`` on (for curricula)."""
        if not 0.0 <= difficulty <= 1.0:
            raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
        self.difficulty = float(difficulty)

    @property
    def robot(self) -> Quadruped | None:
        """The episode's ``quadenv.robot.Quadruped`` (None before ``reset``): its geometry,
        hip offsets and PyBullet's exact state, for diagnostics and evaluation code; the
        policy sees only ``step``'s observation."""
        return self._robot

    @property
    def last_block(self) -> tuple[TrackRecord | None, ContactEstimate | None]:
        """Read-only view of the last ``reset``/``step`` block: ``(record, estimate)``.

        ``record`` is the ``quadenv.robot.TrackRecord`` the robot ran and ``estimate`` the
        estimator's ``estimator.protocol.ContactEstimate`` on it (the ``ann-ukf``'s
        ``ImpactResult`` is its ``detail``), both with leading axis = tick (a step's
        ``ticks_per_step`` ticks; on reset the settle block, whose estimate starts at the
        record's tick 1 because tick 0 reset the filter). ``(None, None)`` before ``reset``.
        Do not modify the arrays.
        """
        return self._record, self._estimate

    @property
    def last_swing(self) -> np.ndarray | None:
        """The gait's commanded swing per tick and leg over the ticks of ``last_block``,
        (ticks, 4) bool (after ``reset``, the settle block's: none); None before ``reset``."""
        return None if self._record is None else self._block_swing.copy()

    # ------------------------------------------------------------------ hooks

    def _make_layout(self) -> ObservationLayout:
        """The observation's named layout (called once, in ``__init__``)."""
        raise NotImplementedError

    def _new_gait(self, geometry) -> TrotGenerator:
        """The episode's gait for the robot's ``geometry``."""
        return TrotGenerator(self.trot, geometry, 1.0 / self.control_hz)

    def _on_reset(self) -> None:
        """The variant's episode state, once the robot has settled (before the first
        observation)."""

    def _run_step(self, action: np.ndarray) -> dict[str, Any]:
        """Run one step's ``ticks_per_step`` control ticks for the (applied) ``action``:
        update ``_record``, ``_estimate``, ``_swing`` and ``_block_swing``, and return the
        outcome's fields that the ticks decide (base_contact, joint_work, peak_foot_force
        and the variant's own)."""
        raise NotImplementedError

    def _make_outcome(self, reached: bool, **fields) -> StepOutcome:
        """The step's outcome from its ``fields``; ``reached``: the base crossed the finish
        line."""
        return StepOutcome(**fields)

    def _get_rew(self, outcome: StepOutcome, fell: bool) -> tuple[float, dict[str, float]]:
        terms = reward_terms(outcome, fell, self.reward_weights)
        return float(sum(terms.values())), terms

    def _tick_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(foot normal force (T, 4) N, normal force on any link of each leg (T, 4) N, the
        estimator's detection flags (T, 4)) over the last block's ticks (at least
        ``ticks_per_step``) for ``info``."""
        return self._record.foot_normal, self._record.leg_normal, self._estimate.detected

    def _under_policy(self, action: np.ndarray) -> np.ndarray:
        """The policy's (checked) ``action`` with the variant's controller beneath it added
        (none here), before ``base_action`` and the clip; called once per step."""
        return action

    def _observe_extra(self, obs: np.ndarray) -> None:
        """Fill the variant's blocks of ``obs`` (before clipping)."""

    def _info_extra(self, info: dict[str, Any]) -> None:
        """Add the variant's diagnostics to ``info`` (same keys, shapes, dtypes always)."""

    # ------------------------------------------------------------------ reset / step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        course = course_option(options)
        if options and "level" in options:
            if self.ladder is None:
                raise ValueError("options['level'] needs a ladder env (make it with ladder= "
                                 f"one of {LADDER_KINDS}; quadenv.ladder)")
            self.level = check_level(options["level"])
        self._start_episode(course)
        self._on_reset()
        obs = self._observation()
        info = self._info()
        # Same keys, shapes and dtypes as a step's info (vector envs stack them): no reward yet.
        info.update(reward_terms=dict.fromkeys(self.reward_term_names, 0.0),
                    is_success=False, fall="", joint_work=0.0)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _start_episode(self, course: Course | None = None) -> None:
        """A new course (``course``, or one drawn from ``np_random``) and robot; the robot
        stands and settles, the estimator starts on it."""
        rng = self.np_random
        if course is None and self.ladder is not None:
            course = ladder_course(self.ladder, self.level, rng, self.terrain_params)
        self.course = course or generate_course(self.terrain, self.difficulty, rng,
                                                self.terrain_params)
        self._last_outcome = (False, False)
        self.physics = sample_physics(self.randomization, rng)
        self.scene.reset()
        self.scene.add_ground(friction=self.physics.friction)
        build_course(self.scene, self.course, friction=self.physics.friction,
                     visual=self.render_mode is not None)
        # Standing on the course at the spawn point (a gaps course's platform is raised).
        stand_z = self.trot.stance_depth + FOOT_RADIUS + 0.005 + float(self.course.height_at(0.0))
        self._robot = robot = Quadruped(
            self.scene, rng, base_position=(0.0, 0.0, stand_z),
            motor=self.physics.motor, noise=self.physics.noise,
            foot_friction=self.physics.friction, mass_scale=self.physics.mass_scale,
            sensors=self.sensors)
        self.gait = self._new_gait(robot.geometry)
        q_stand, _ = self.gait.stand()
        robot.reset_joints(q_stand + rng.uniform(-0.02, 0.02, (4, 2)))
        n_settle = int(round(SETTLE_TIME * self.control_hz))
        record = robot.track(np.repeat(q_stand[None], n_settle, 0),
                             np.zeros((n_settle, 4, 2)))
        self._record = record
        # The readings the driver holds are never NaN: tick 0 starts the estimator whatever.
        geometry = robot.geometry
        self.estimator.reset(record.first_sensor_block(), RobotDescription(
            robot.hip_offsets, geometry.link1, geometry.link2))
        self._estimate = self.estimator.run(record.sensor_block().ticks(1))
        self._swing = np.zeros(4, dtype=bool)  # no swing commanded yet (the robot stood)
        self._block_swing = np.zeros((n_settle, 4), dtype=bool)
        self._action = np.zeros(self.action_space.shape, dtype=float)
        self._x = robot.base_position_rpy()[0][0]
        self._steps = 0  # policy steps this episode (the time limit)

    def step(self, action: np.ndarray):
        if self._robot is None:
            raise RuntimeError("call reset() before step()")
        action = checked_action(action, self.action_space.shape, self.action_meaning)
        action = self.applied_action(self._under_policy(action))
        fields = self._run_step(action)
        position, rpy = self._robot.base_position_rpy()  # the truth: task, reward, fall rules
        reached = bool(position[0] >= self.course.finish_x)
        outcome = self._make_outcome(
            reached, progress=float(position[0] - self._x), step_time=self.dt,
            roll=float(rpy[0]), pitch=float(rpy[1]),
            body_height=float(position[2] - self.course.height_at(position[0])),
            action=action, previous_action=self._action, **fields)
        self._x = float(position[0])
        fall = fall_reason(outcome, self.fall_limits)
        success = fall is None and reached
        reward, terms = self._get_rew(outcome, fell=fall is not None)
        self._action = action
        obs = self._observation()
        obs, reward, fall, terms = finite_or_diverged(obs, reward, fall, terms)
        info = self._info()
        info.update(reward_terms=terms, is_success=bool(success), fall=fall or "",
                    joint_work=outcome.joint_work)
        if self.render_mode == "human":
            self.render()
        self._steps += 1
        terminated = fall is not None or success
        if terminated:
            self._last_outcome = (bool(success), fall is not None)
        truncated = not terminated and self._steps >= self.max_episode_steps
        return obs, reward, bool(terminated), bool(truncated), info

    # ------------------------------------------------------------------ observation / info

    def _observation(self) -> np.ndarray:
        """The observation at the end of a block, from the sensor readings of its last tick
        (encoders, current, gyro, attitude filter), then the variant's blocks
        (``_observe_extra``), clipped to the bounds."""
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
        self._observe_extra(obs)
        obs = np.clip(obs, self._obs_low, self._obs_high).astype(np.float32)
        # A copy for a controller under the policy (``_under_policy``): it reads what the
        # policy was given, whatever the caller does to the array.
        self._last_obs = obs.copy()
        return obs

    def _info(self) -> dict[str, Any]:
        """Diagnostics of the last block, then the variant's (``_info_extra``). Every entry
        has the same shape and dtype on every step and on reset, as vector envs require:
        the per-tick arrays hold the block's last ``ticks_per_step`` ticks (on reset, the
        end of the settle block)."""
        n = self.ticks_per_step
        foot_normal, leg_normal, detected = self._tick_arrays()
        leg = leg_normal[-n:]
        info: dict[str, Any] = {
            "x_position": float(self._x),
            "swing": self._swing.copy(),
            "true_normal_force": foot_normal[-n:].max(axis=0),
            "true_contact_ticks": foot_normal[-n:] >= CONTACT_THRESHOLD,
            "true_leg_contact_ticks": leg >= CONTACT_THRESHOLD,
            "true_leg_normal_force": leg.max(axis=0),
            "estimated_force": self._estimate.force[-1].copy(),
            "estimated_detected": self._estimate.detected[-1].copy(),
            "estimated_contact_ticks": detected[-n:].copy(),
        }
        if self.ladder is not None:
            info["terrain_level"] = int(self.level)
        self._info_extra(info)
        return info

    # ------------------------------------------------------------------ rendering / close

    def render(self):
        if self.render_mode is None or self._robot is None:
            return None
        target, _ = self._robot.base_pose()
        if self.render_mode == "human":
            self.scene.client.resetDebugVisualizerCamera(1.2, 50.0, -20.0, target.tolist())
            wait = self.dt - (time.perf_counter() - self._last_frame_time)
            if wait > 0:
                time.sleep(wait)
            self._last_frame_time = time.perf_counter()
            return None
        width, height = self.render_size
        c = self.scene.client
        view = c.computeViewMatrixFromYawPitchRoll(target.tolist(), 1.3, 50.0, -20.0, 0.0, 2)
        proj = c.computeProjectionMatrixFOV(60.0, width / height, 0.05, 20.0)
        _, _, rgba, _, _ = c.getCameraImage(width, height, view, proj,
                                            renderer=pybullet.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]

    def close(self) -> None:
        if getattr(self, "scene", None) is not None:
            self.scene.close()
            self.scene = None
        self._robot = None
