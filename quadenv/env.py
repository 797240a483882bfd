"""``QuadImpactEnv``: the quadruped trotting over random steps and obstacles, with the
sensor-free impact estimate as an observation. Composes robot, terrain, gait, task and
estimator; each lives in its own module."""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from estimator.ann import load_model, pretrained_path
from estimator.body import BodyFeatureStream
from estimator.impact import foot_force_std
from estimator.pipeline import ImpactEstimator, ImpactResult, load_calibration
from quadenv.bullet import pybullet
from quadenv.observation import IMPACT_OBS, ImpactObs, ObservationLayout, observation_layout
from quadenv.randomization import DomainRandomization, EpisodePhysics, sample_physics
from quadenv.robot import CONTROL_RATE_HZ, Quadruped, Scene, TrackRecord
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
from quadenv.trot import N_SWING_PARAMS, TrotGenerator, TrotParams, action_to_swing_params

FOOT_RADIUS = 0.02  # m, the URDF's sphere foot
SETTLE_TIME = 0.2  # s of standing before the first observation
DEFAULT_SENSORS = SensorParams()  # the robot's sensors unless told otherwise


def _display_available() -> bool:
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def step_rates(control_hz: float, policy_hz: float = 40.0) -> dict[str, float]:
    """``QuadImpactEnv``'s ``control_hz`` and the policy rate nearest ``policy_hz`` that
    splits it into a whole number (>= 10) of ticks: 40 Hz at 1 kHz, 500/12 Hz at 500 Hz."""
    ticks = max(10, round(control_hz / policy_hz))
    return {"control_hz": control_hz, "policy_hz": control_hz / ticks}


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


def _course_option(options: dict[str, Any] | None) -> Course | None:
    """``reset(options={"course": Course})``: run that course instead of a random one."""
    course = (options or {}).get("course")
    if course is not None and not isinstance(course, Course):
        raise TypeError(f"options['course'] must be a quadenv.terrain.Course, got "
                        f"{type(course).__name__}")
    return course


class QuadImpactEnv(gym.Env, EzPickle):
    """A 2-DoF-leg quadruped trots along a course of random steps and obstacles; the policy
    reshapes each leg's swing, seeing foot impacts only through motor currents.

    ## Description
    A 10 kg quadruped (hip + knee per leg, links 0.25 m) trots forward (+x) along a course
    made of slabs (steps up and down) and bars across the path. Beneath the policy runs a
    nominal trot (``quadenv.trot``: period 0.4 s, half of it in swing, Bezier swings timed by
    a minimum-jerk phase) tracked by joint PD control through a motor model at 1 kHz, one
    PyBullet step per control tick. The policy acts at 40 Hz (25 ticks per step) and adjusts
    the swing of each leg. The sensor-free impact estimator of Huynh & Bae (ANN no-load
    torque + UKF on the measured motor currents, ``estimator``) runs on all four legs every
    control tick, and its foot-force estimate is part of the observation.

    The robot sees itself through the sensors a real one has (``sensors``, see Sensors
    below): quantised encoders (the PD law runs on them), the driver's current ADC and a
    base IMU. Policy and estimator get only these readings; PyBullet's exact state is used
    for the reward, the fall rules and the privileged ``impact_obs="true"`` channel.

    ## Action Space
    ``Box(-1, 1, (12,), float32)``: per leg (FL, FR, HL, HR, in that order) three numbers,
    each mapped piecewise linearly (-1 -> low, 0 -> nominal, +1 -> high); the zero action is
    the nominal gait. Out-of-range values are clipped to [-1, 1]; NaN or inf raises
    ``ValueError``. The parameters reach the trajectory through a 20 ms low-pass.

    | index | quantity (leg = index // 3) | low | nominal | high | unit |
    |---|---|---|---|---|---|
    | 3 leg + 0 | swing clearance: apex above the higher end point | 0.02 | 0.05 | 0.16 | m |
    | 3 leg + 1 | step length: swing from x0 - L/2 to x0 + L/2 | 0.0 | 0.10 | 0.20 | m |
    | 3 leg + 2 | touchdown height, + up (swing end and next stance) | -0.08 | 0.0 | 0.10 | m |

    ## Observation Space
    ``Box(low, high, (n,), float32)``, SI units, legs in the order FL, FR, HL, HR and joints
    (hip, knee) within a leg; values are clipped to the bounds. ``env.unwrapped.layout``
    names every slice (``layout["q"]``); ``quadenv.observation`` defines it.

    | index | quantity | unit | bounds |
    |---|---|---|---|
    | 0-1 | body roll, pitch (the IMU's attitude filter) | rad | +-pi |
    | 2-4 | body angular velocity, body frame (x, y, z) (gyro reading) | rad/s | +-50 |
    | 5-12 | joint angles, (leg, joint) (encoder readings) | rad | +-2 pi |
    | 13-20 | joint velocities (the drivers' filtered difference) | rad/s | +-200 |
    | 21-28 | measured motor currents (the driver's ADC reading) | A | +-50 |
    | 29-30 | gait phase: sin(2 pi phi), cos(2 pi phi), phi of FL | - | +-1 |
    | 31-34 | swing flags per leg (1 = commanded swing) | - | 0..1 |
    | 35-46 | the last action (clipped) | - | +-1 |
    | 47-54 | impact channel: foot force (x, z) per leg, body frame | N | +-5000 |
    | 55-58 | impact channel: contact/impact flag per leg | - | 0..1 |
    | 59-66 | (``"estimated_with_std"`` only) detection floor (x, z) per leg | N | 0..5000 |

    Every sensor entry is the reading at the step's last control tick (taken at that tick's
    start, the last reading the robot's software has); joint readings hold their last value
    over a dropped sample, so no observation is ever NaN.

    The impact channel depends on ``impact_obs``: ``"estimated"`` gives the estimator's
    F = -J^-T (T_f - T_p, dead-banded) and its detection flag at the step's last tick (the
    estimator takes the readings, with flagged samples as missing data,
    ``TrackRecord.estimator_inputs``);
    ``"estimated_with_std"`` adds the estimate's uncertainty as its detection floor, the
    foot force (x, z) whose joint torques equal this tick's state-dependent threshold (the
    no-load error the estimator must tolerate here; n = 67); ``"true"``
    gives PyBullet's contact force on the foot link (normal + friction; privileged, for
    comparison) and normal force >= 1 N; ``"none"`` drops indices 47 onwards (n = 47). The
    estimator runs in every mode, so ``info`` has the same keys whatever is observed.

    ## Rewards
    The reward is the sum of six terms (``quadenv.task.reward_terms``, weights in
    ``RewardWeights``), each reported in ``info["reward_terms"]``:

    - ``forward`` = w_f * min(dx / dt, v_max): base displacement along +x over the step
      (dt = 0.025 s), speed counted up to v_max = 0.6 m/s;
    - ``upright`` = w_u * cos(roll) * cos(pitch);
    - ``fall`` = -w_fall (50) on the step that ends in a fall, else 0;
    - ``energy`` = -w_e * sum over ticks and joints |tau * omega| * dt_tick (J);
    - ``smoothness`` = -w_s * ||a_t - a_(t-1)||^2;
    - ``impact`` = -w_i * sum_legs max(0, F_peak - F_soft), F_peak the foot's true peak
      normal force in the step (privileged: used in the reward, never in the observation
      unless ``impact_obs="true"``), F_soft = 200 N.

    ## Starting State
    The robot stands at x = 0 on the flat run-up (features start at 1 m), base 0.425 m above
    the ground, joints at the nominal stance plus U(-0.02, 0.02) rad, and settles for 0.2 s
    of standing control before the first observation; the estimator starts with it.

    ## Episode End
    Terminated on a fall (base centre below 0.15 m above the surface under it, |roll| or
    |pitch| > 0.7 rad, or the base touching anything; ``info["fall"]`` names it, and is ""
    otherwise), or on success: the base crossing the finish line at x = 6 m
    (``info["is_success"]``).
    Truncated by the registration's ``max_episode_steps`` (800 steps = 20 s).
    ``reset(options={"course": course})`` runs a given ``quadenv.terrain.Course`` (e.g. one
    box to test a reaction) instead of drawing one.

    ## Arguments
    ``gymnasium.make("quadenv:QuadImpact-v0", **kwargs)`` with

    | argument | default | meaning |
    |---|---|---|
    | terrain | "mixed" | "flat", "steps", "obstacles" or "mixed" |
    | difficulty | 1.0 | in [0, 1], scales every height (0 = flat) |
    | impact_obs | "estimated" | impact channel: "estimated", "estimated_with_std", "true", "none" |
    | estimator_preset | "calibrated" | filter preset, "calibrated" or "paper" |
    | estimator_model | "body" | shipped torque model: "body" (with the IMU), "extended", "paper" |
    | policy_hz | 40.0 | policy rate; control_hz / policy_hz ticks per step (an integer >= 10) |
    | randomization | None | a ``DomainRandomization`` (friction, masses, k_t, noise), or None |
    | sensors | ``SensorParams()`` | the robot's sensors (table below); None: ideal (exact state) |
    | render_mode | None | "rgb_array" (TinyRenderer, headless) or "human" (GUI) |
    | render_width, render_height | 320, 240 | rgb_array image size, px |
    | course_length | 6.0 | x of the finish line, m |
    | control_hz | 1000.0 | control rate = physics rate (one PyBullet step per tick), Hz |
    | estimator_calibration | None | a ``quadimpact-calibrate`` file (replaces the preset) |
    | base_action | None | the zero action's meaning: 3 swing numbers per leg, or an action |

    With ``base_action`` the gait runs clip(action + base_action, -1, 1): a policy learns a
    residual on a fixed gait (e.g. the best blind constant, ``quadimpact-blind-baseline``).

    Physical constants are grouped in frozen dataclasses (``TrotParams``, ``TerrainParams``,
    ``RewardWeights``, ``FallLimits``), passed as ``trot``, ``terrain_params``,
    ``reward_weights``, ``fall_limits``.

    ## Sensors
    ``sensors`` is a frozen ``quadenv.sensors.SensorParams`` (its docstring gives the reason
    for each value); offsets and biases are drawn per episode from the env's seeded
    generator, so a seed fixes every reading. Defaults:

    | parameter | default | unit | meaning |
    |---|---|---|---|
    | encoder_bits | 14 | bit | motor-shaft encoder: 2 pi / (2^14 * 9) = 4.26e-5 rad at the joint |
    | velocity_cutoff_hz | 200 | Hz | low-pass on the angle's difference: 0.90 ms lag on a ramp |
    | velocity_range | 100 | rad/s | full scale of the velocity reading (3x no-load speed) |
    | current_adc_bits | 12 | bit | current ADC over +-current_range: a step of 0.0195 A |
    | current_range | 40 | A | the ADC's rails; a reading beyond is clipped and flagged |
    | current_offset_std | 0.02 | A | per-episode, per-joint offset of the reading |
    | current_latency_ticks | 0 | tick | 1: tick k reports the sample of tick k-1 |
    | gyro_noise_std | 0.005 | rad/s | white noise per 1 kHz sample (BMI088-class) |
    | gyro_bias_range | 0.01 | rad/s | per-episode bias U(-range, range) per axis |
    | accel_noise_std | 0.05 | m/s^2 | white noise per 1 kHz sample (BMI088-class) |
    | accel_bias_range | 0.1 | m/s^2 | per-episode bias U(-range, range) per axis |
    | attitude_time_constant | 1.0 | s | complementary filter: gyro pulled to the accel's tilt |
    | faults | none | - | ``SensorFaults``: dropped samples, stuck encoders, saturation |

    The driver's current noise (the paper's +-10 % uniform relative noise and a 0.02 A
    floor, ``DriverNoise``, randomised with ``randomization``) comes before the ADC.
    ``sensors=None`` gives the simulator's exact joint state and IMU (the driver noise
    stays): the ablation of the sensor model.

    ## Version History
    - v0: initial release. Later in v0: observations and the estimator's inputs come from
      the sensor model (``sensors``, on by default); ``sensors=None`` gives the exact state.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 40}

    def __init__(
        self,
        terrain: str = "mixed",
        difficulty: float = 1.0,
        impact_obs: ImpactObs = "estimated",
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
        reward_weights: RewardWeights | None = None,
        fall_limits: FallLimits | None = None,
        control_hz: float = CONTROL_RATE_HZ,
        estimator_calibration: str | None = None,
        base_action: tuple[float, ...] | None = None,
    ) -> None:
        EzPickle.__init__(
            self, terrain=terrain, difficulty=difficulty, impact_obs=impact_obs,
            estimator_preset=estimator_preset, estimator_model=estimator_model,
            policy_hz=policy_hz, randomization=randomization, sensors=sensors,
            render_mode=render_mode, render_width=render_width,
            render_height=render_height, course_length=course_length, trot=trot,
            terrain_params=terrain_params, reward_weights=reward_weights,
            fall_limits=fall_limits, control_hz=control_hz,
            estimator_calibration=estimator_calibration, base_action=base_action)
        if terrain not in TERRAIN_KINDS:
            raise ValueError(f"terrain must be one of {TERRAIN_KINDS}, got {terrain!r}")
        if not 0.0 <= difficulty <= 1.0:
            raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
        if impact_obs not in IMPACT_OBS:
            raise ValueError(f"impact_obs must be one of {IMPACT_OBS}, got {impact_obs!r}")
        if randomization is not None and not isinstance(randomization, DomainRandomization):
            raise TypeError(f"randomization must be a DomainRandomization or None, got "
                            f"{type(randomization).__name__}")
        if sensors is not None and not isinstance(sensors, SensorParams):
            raise TypeError(f"sensors must be a SensorParams or None, got "
                            f"{type(sensors).__name__}")
        if not 100.0 <= control_hz <= 2000.0:
            raise ValueError(f"control_hz must be in [100, 2000] Hz (one physics step per "
                             f"control tick), got {control_hz}")
        ticks = control_hz / policy_hz if policy_hz > 0 else 0.0
        if not (abs(ticks - round(ticks)) < 1e-9 and 10 <= round(ticks)):
            raise ValueError(f"policy_hz must divide control_hz = {control_hz:g} Hz into an "
                             f"integer >= 10 ticks (at 1 kHz e.g. 25, 40, 50), got {policy_hz}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got "
                             f"{render_mode!r}")
        self.terrain = terrain
        self.difficulty = float(difficulty)
        self.impact_obs = impact_obs
        self.render_mode = render_mode
        self.render_size = (int(render_width), int(render_height))
        self.ticks_per_step = int(round(ticks))
        self.control_hz = float(control_hz)
        self.dt = self.ticks_per_step / self.control_hz
        self.metadata = {**self.metadata, "render_fps": policy_hz}
        self.trot = trot or TrotParams()
        base_terrain = terrain_params or TerrainParams()
        self.terrain_params = TerrainParams(**{**vars(base_terrain), "length": course_length})
        self.reward_weights = reward_weights or RewardWeights()
        self.fall_limits = fall_limits or FallLimits()
        self.randomization = randomization
        self.sensors = sensors
        self.layout: ObservationLayout = observation_layout(impact_obs)
        self.action_space = spaces.Box(-1.0, 1.0, (4 * N_SWING_PARAMS,), np.float32)
        self._base_action = base_action_vector(base_action, self.action_space.shape)
        low, high = self.layout.bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        if render_mode == "human" and not _display_available():
            raise RuntimeError("render_mode='human' opens PyBullet's GUI and needs a display "
                               "(DISPLAY is unset); use render_mode='rgb_array' headless")
        self.scene = Scene(time_step=1.0 / self.control_hz, gui=render_mode == "human")
        self.estimator_model = estimator_model
        if estimator_calibration is None:
            self._estimator = ImpactEstimator.from_pretrained(
                preset=estimator_preset, model=estimator_model, batch_shape=(4,),
                dt=1.0 / self.control_hz)
        else:  # the user's own calibration of the shipped model (e.g. at another rate)
            self._estimator = ImpactEstimator(
                load_model(pretrained_path(estimator_model)),
                load_calibration(Path(estimator_calibration)), batch_shape=(4,),
                dt=1.0 / self.control_hz)
        self._body_stream: BodyFeatureStream | None = None  # the IMU's body features
        self._robot: Quadruped | None = None
        self._record: TrackRecord | None = None  # the last block's, leading axis = tick
        self._estimate: ImpactResult | None = None  # the last block's, leading axis = tick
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
    def last_block(self) -> tuple[TrackRecord | None, ImpactResult | None]:
        """Read-only view of the last ``reset``/``step`` block: ``(record, estimate)``.

        ``record`` is the ``quadenv.robot.TrackRecord`` the robot ran and ``estimate`` the
        estimator's ``ImpactResult`` on it, both with leading axis = tick (a step's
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

    # ------------------------------------------------------------------ reset / step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._start_episode(_course_option(options))
        return self._first_observation(REWARD_TERM_NAMES)

    def _first_observation(self, reward_term_names: tuple[str, ...]):
        """``reset``'s (obs, info) once the episode has started."""
        obs = self._observation()
        info = self._info(self._record)
        # Same keys, shapes and dtypes as a step's info (vector envs stack them): no reward yet.
        info.update(reward_terms=dict.fromkeys(reward_term_names, 0.0),
                    is_success=False, fall="", joint_work=0.0)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _new_gait(self, geometry) -> TrotGenerator:
        return TrotGenerator(self.trot, geometry, 1.0 / self.control_hz)

    def _start_episode(self, course: Course | None = None) -> None:
        """A new course (``course``, or one drawn from ``np_random``) and robot; the robot
        stands and settles, the estimator starts on it."""
        rng = self.np_random
        self.course = course or generate_course(self.terrain, self.difficulty, rng,
                                                self.terrain_params)
        self.physics = sample_physics(self.randomization, rng)
        self.scene.reset()
        self.scene.add_ground(friction=self.physics.friction)
        build_course(self.scene, self.course, friction=self.physics.friction,
                     visual=self.render_mode is not None)
        self._robot = robot = Quadruped(
            self.scene, rng, base_position=(0.0, 0.0, self.trot.stance_depth + FOOT_RADIUS + 0.005),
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
        # The readings the driver holds are never NaN: tick 0 starts the filter whatever.
        self._body_stream = BodyFeatureStream(robot.hip_offsets, 1.0 / self.control_hz)
        body = self._body_features(record)
        self._estimator.reset(record.q[0], record.dq[0], body=None if body is None else body[0])
        q, dq, current = record.estimator_inputs()
        self._estimate = self._estimator.run(q[1:], dq[1:], current[1:],
                                             None if body is None else body[1:])
        self._swing = np.zeros(4, dtype=bool)  # no swing commanded yet (the robot stood)
        self._block_swing = np.zeros((n_settle, 4), dtype=bool)
        self._action = np.zeros(self.action_space.shape, dtype=float)
        self._x = robot.base_state()[0][0]

    def step(self, action: np.ndarray):
        if self._robot is None:
            raise RuntimeError("call reset() before step()")
        action = self.applied_action(checked_action(
            action, self.action_space.shape,
            "(4 legs x [clearance, step length, touchdown offset])"))
        robot = self._robot
        block = self.gait.advance(action_to_swing_params(action.reshape(4, N_SWING_PARAMS),
                                                         self.trot), self.ticks_per_step)
        record = robot.track(block.q_des, block.dq_des)
        self._record = record
        self._estimate = self._estimator.run(*record.estimator_inputs(),
                                             self._body_features(record))
        self._block_swing = block.swing
        self._swing = block.swing[-1]
        position, rpy, _, _ = robot.base_state()  # the truth: task, reward and fall rules
        outcome = StepOutcome(
            progress=float(position[0] - self._x), step_time=self.dt, roll=float(rpy[0]),
            pitch=float(rpy[1]),
            body_height=float(position[2] - self.course.height_at(position[0])),
            base_contact=bool(record.base_contact.any()),
            joint_work=float(np.abs(record.applied_torque * record.true_dq).sum()
                             / self.control_hz),
            action=action, previous_action=self._action,
            peak_foot_force=record.foot_normal.max(axis=0))
        self._x = float(position[0])
        fall = fall_reason(outcome, self.fall_limits)
        success = fall is None and position[0] >= self.course.finish_x
        reward, terms = self._get_rew(outcome, fell=fall is not None)
        self._action = action
        obs = self._observation()
        obs, reward, fall, terms = finite_or_diverged(obs, reward, fall, terms)
        info = self._info(record)
        info.update(reward_terms=terms, is_success=bool(success), fall=fall or "",
                    joint_work=outcome.joint_work)
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(fall is not None or success), False, info

    def _body_features(self, record: TrackRecord) -> np.ndarray | None:
        """The IMU's per-leg features of a block (``estimator.body``), (T, 4, 4), for a
        ``body`` model (None otherwise); keeps the gyro history across blocks."""
        if not self._estimator.n_body:
            return None
        return self._body_stream(record.imu_gyro, record.imu_accel)

    def _get_rew(self, outcome: StepOutcome, fell: bool) -> tuple[float, dict[str, float]]:
        terms = reward_terms(outcome, fell, self.reward_weights)
        return float(sum(terms.values())), terms

    # ------------------------------------------------------------------ observation / info

    def _observation(self) -> np.ndarray:
        """The observation at the end of a block, from the sensor readings of its last tick
        (encoders, current, gyro, attitude filter); only the ``"true"`` impact channel reads
        PyBullet."""
        robot, record, layout = self._robot, self._record, self.layout
        phase = self.gait.phase()
        obs = np.empty(layout.size)
        obs[layout["orientation"]] = record.attitude[-1]
        obs[layout["angular_velocity"]] = record.imu_gyro[-1]
        obs[layout["q"]] = record.q[-1].ravel()
        obs[layout["dq"]] = record.dq[-1].ravel()
        obs[layout["current"]] = record.measured_current[-1].ravel()
        obs[layout["phase"]] = (np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase))
        obs[layout["swing"]] = self._swing
        obs[layout["last_action"]] = self._action
        if self.impact_obs.startswith("estimated"):
            est = self._estimate
            obs[layout["impact_force"]] = est.force[-1].ravel()
            obs[layout["impact_flag"]] = est.detected[-1]
            if "impact_force_std" in layout:
                floor = est.threshold[-1]
                obs[layout["impact_force_std"]] = foot_force_std(
                    record.q[-1], floor[:, :, None] * np.eye(2) * floor[:, None, :],
                    self._estimator.geometry).ravel()
        elif self.impact_obs == "true":
            force = robot.contacts(foot_force=True).foot_force
            obs[layout["impact_force"]] = force.ravel()
            obs[layout["impact_flag"]] = record.foot_normal[-1] >= CONTACT_THRESHOLD
        return np.clip(obs, self._obs_low, self._obs_high).astype(np.float32)

    def _info(self, record) -> dict[str, Any]:
        """Diagnostics of the last block. Every entry has the same shape and dtype on every
        step and on reset, as vector envs require: the per-tick arrays hold the block's last
        ``ticks_per_step`` ticks (on reset, the end of the settle block)."""
        n = self.ticks_per_step
        info: dict[str, Any] = {
            "x_position": float(self._x),
            "swing": self._swing.copy(),
            "true_normal_force": record.foot_normal[-n:].max(axis=0),
            "true_contact_ticks": record.foot_normal[-n:] >= CONTACT_THRESHOLD,
            "estimated_force": self._estimate.force[-1].copy(),
            "estimated_detected": self._estimate.detected[-1].copy(),
            "estimated_contact_ticks": self._estimate.detected[-n:].copy(),
        }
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
