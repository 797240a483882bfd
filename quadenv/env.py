"""``QuadImpactEnv``: the quadruped trotting over random steps and obstacles, with the
sensor-free impact estimate as an observation. The shared plumbing (scene, robot, course,
estimator, the step's skeleton) is ``quadenv.base_env``'s; this module fills in the clock
trot's control block and the impact channel."""

from __future__ import annotations

import warnings
from typing import Any, Literal

import numpy as np

from quadenv.base_env import (
    DEFAULT_SENSORS,
    FOOT_RADIUS,
    SETTLE_TIME,
    QuadImpactBaseEnv,
    base_action_vector,
    checked_action,
    finite_or_diverged,
)
from quadenv.observation import IMPACT_OBS, ImpactObs, ObservationLayout, observation_layout
from quadenv.randomization import DomainRandomization
from quadenv.rates import CONTROL_RATE_HZ, step_rates
from quadenv.sensors import SensorParams
from quadenv.task import CONTACT_THRESHOLD, FallLimits, RewardWeights
from quadenv.terrain import TerrainParams
from quadenv.trot import N_SWING_PARAMS, TrotParams, action_to_swing_params

# The shared helpers, importable from here as before the base class.
__all__ = ["DEFAULT_SENSORS", "FOOT_RADIUS", "SETTLE_TIME", "QuadImpactEnv",
           "base_action_vector", "checked_action", "finite_or_diverged", "step_rates"]


def _channel_or_deprecated(channel: str, impact_obs: str | None) -> str:
    """``channel``, or the deprecated ``impact_obs`` with a DeprecationWarning."""
    if impact_obs is None:
        return channel
    if channel != "estimated" and channel != impact_obs:
        raise ValueError(f"give the impact channel once: channel={channel!r} and the "
                         f"deprecated impact_obs={impact_obs!r}; use channel only")
    warnings.warn("QuadImpactEnv's impact_obs is deprecated and will be removed; use "
                  f"channel={impact_obs!r}", DeprecationWarning, stacklevel=3)
    return impact_obs


class QuadImpactEnv(QuadImpactBaseEnv):
    """A 2-DoF-leg quadruped trots along a course of random steps and obstacles; the policy
    reshapes each leg's swing, seeing foot impacts only through motor currents.

    ## Description
    A 10 kg quadruped (hip + knee per leg, links 0.25 m) trots forward (+x) along a course
    made of slabs (steps up and down) and bars across the path. Beneath the policy runs a
    nominal trot (``quadenv.trot``: period 0.4 s, half of it in swing, Bezier swings timed by
    a minimum-jerk phase) tracked by joint PD control through a motor model at 1 kHz, one
    PyBullet step per control tick. The policy acts at 40 Hz (25 ticks per step) and adjusts
    the swing of each leg. A sensor-free contact estimator runs on all four legs every
    control tick, and its foot-force estimate is part of the observation: by default the
    generalized-momentum observer of each leg on the moving base with a network for what its
    rigid-body model lacks (``estimator.hybrid``), or by name any registered one, among them
    the paper's method (Huynh & Bae: ANN no-load torque + UKF on the measured motor
    currents, ``estimator="ann-ukf"``).

    The robot sees itself through the sensors a real one has (``sensors``, see Sensors
    below): quantised encoders (the PD law runs on them), the driver's current ADC and a
    base IMU. Policy and estimator get only these readings; PyBullet's exact state is used
    for the reward, the fall rules and the privileged ``channel="true"``.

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

    The impact channel depends on ``channel``: ``"estimated"`` gives the estimator's foot
    force F = -J^-T (the external joint torque, dead-banded) and its detection flag at the
    step's last tick (the estimator takes the readings, with flagged samples as missing
    data, ``TrackRecord.sensor_block``);
    ``"estimated_with_std"`` adds the estimate's uncertainty as its detection floor, the
    foot force (x, z) whose joint torques equal this tick's threshold (the no-load error the
    estimator must tolerate here; n = 67); ``"true"``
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
      unless ``channel="true"``), F_soft = 200 N.

    ## Starting State
    The robot stands at x = 0 on the flat run-up (features start at 1 m), base 0.425 m above
    the ground, joints at the nominal stance plus U(-0.02, 0.02) rad, and settles for 0.2 s
    of standing control before the first observation; the estimator starts with it.

    ## Episode End
    Terminated on a fall (base centre below 0.15 m above the surface under it, |roll| or
    |pitch| > 0.7 rad, or the base touching anything; ``info["fall"]`` names it, and is ""
    otherwise), or on success: the base crossing the finish line at x = 6 m
    (``info["is_success"]``).
    ``policy_hz=None`` is 500/12 Hz at 500 Hz (12 ticks, 24 ms) and 40 Hz at 1 kHz;
    ``control_hz=1000`` gives the episodes of the rate before issue 31 bit for bit.

    Truncated after 20 s simulated, by the env itself at any rate (``max_episode_steps``:
    834 steps at the default rate, 800 at 1 kHz and 40 Hz).
    ``reset(options={"course": course})`` runs a given ``quadenv.terrain.Course`` (e.g. one
    box to test a reaction) instead of drawing one.

    ## Arguments
    ``gymnasium.make("quadenv:QuadImpact-v0", **kwargs)`` with

    | argument | default | meaning |
    |---|---|---|
    | terrain | "mixed" | "flat", "steps", "obstacles" or "mixed" |
    | difficulty | 1.0 | in [0, 1], scales every height (0 = flat) |
    | channel | "estimated" | impact channel: "estimated", "estimated_with_std", "true", "none" |
    | estimator | None | registered name or object; None: "momentum-hybrid" (below) |
    | estimator_options | None | the named estimator's options (``estimator.registry``) |
    | estimator_preset | "calibrated" | ann-ukf's filter preset, "calibrated" or "paper" |
    | estimator_model | "body" | ann-ukf's torque model: "body" (IMU), "extended", "paper" |
    | policy_hz | None | policy rate (ticks per step: an integer >= 10); None: nearest 40 Hz |
    | randomization | None | a ``DomainRandomization`` (friction, masses, k_t, noise), or None |
    | sensors | ``SensorParams()`` | the robot's sensors (table below); None: ideal (exact state) |
    | render_mode | None | "rgb_array" (TinyRenderer, headless) or "human" (GUI) |
    | render_width, render_height | 320, 240 | rgb_array image size, px |
    | course_length | 6.0 | x of the finish line, m |
    | control_hz | 500.0 | control rate = physics rate (one PyBullet step a tick), Hz |
    | estimator_calibration | None | a ``quadimpact-calibrate`` file (replaces the preset) |
    | base_action | None | the zero action's meaning: 3 swing numbers per leg, or an action |
    | ladder | None | a terrain ladder's kind (``quadenv.ladder.LADDER_KINDS``): its courses |
    | level | 0 | the ladder's level (0..14) from the first episode; ``reset`` option too |
    | impact_obs | None | deprecated name of ``channel`` (a DeprecationWarning; not with it) |

    With ``base_action`` the gait runs clip(action + base_action, -1, 1): a policy learns a
    residual on a fixed gait (e.g. the best blind constant, ``quadimpact-blind-baseline``).

    ``estimator``: the contact estimator behind the ``estimated`` channels, by registered
    name (``estimator.estimator_names()``: "momentum-hybrid", "momentum-observer",
    "ann-ukf", "inverse-dynamics", "raw-residual", "oracle", and any a package registers)
    with its ``estimator_options``, or an object following ``estimator.protocol``. None is
    "momentum-hybrid" at the rates its network ships at (500 Hz, 1 kHz; "momentum-observer"
    elsewhere), or "ann-ukf" when ``estimator_preset``, ``estimator_model`` or
    ``estimator_calibration`` is given (they are its options).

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
      Later in v0: the impact channel's argument ``impact_obs`` became ``channel``, the name
      the event env uses (``impact_obs=`` still works for one release, with a
      DeprecationWarning); the class is a subclass of ``quadenv.base_env.QuadImpactBaseEnv``,
      with bit-identical episodes. Later in v0 (issue 31): physics and control at 500 Hz
      by default with the estimator's 500 Hz calibration, a 24 ms policy step (12 ticks),
      and the 20 s time limit kept by the env itself (the registration has none);
      ``control_hz=1000`` gives the earlier episodes bit for bit. Later in v0 (issue 32):
      any contact estimator (``estimator``), the momentum hybrid by default;
      ``estimator="ann-ukf"`` gives the earlier episodes bit for bit; ``info`` has the
      any-link truth (``true_leg_contact_ticks``, ``true_leg_normal_force``).
    """

    channels = IMPACT_OBS
    action_size = 4 * N_SWING_PARAMS
    action_meaning = "(4 legs x [clearance, step length, touchdown offset])"

    def __init__(
        self,
        terrain: str = "mixed",
        difficulty: float = 1.0,
        channel: ImpactObs = "estimated",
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
        impact_obs: ImpactObs | None = None,
        estimator: str | Any | None = None,
        estimator_options: dict[str, Any] | None = None,
        ladder: str | None = None,
        level: int = 0,
    ) -> None:
        super().__init__(
            terrain=terrain, difficulty=difficulty,
            channel=_channel_or_deprecated(channel, impact_obs),
            estimator_preset=estimator_preset, estimator_model=estimator_model,
            policy_hz=policy_hz, randomization=randomization, sensors=sensors,
            render_mode=render_mode, render_width=render_width,
            render_height=render_height, course_length=course_length, trot=trot,
            terrain_params=terrain_params, reward_weights=reward_weights,
            fall_limits=fall_limits, control_hz=control_hz,
            estimator_calibration=estimator_calibration, base_action=base_action,
            estimator=estimator, estimator_options=estimator_options, ladder=ladder,
            level=level)

    @property
    def impact_obs(self) -> str:
        """Deprecated: ``channel``."""
        warnings.warn("QuadImpactEnv.impact_obs is deprecated; read channel",
                      DeprecationWarning, stacklevel=2)
        return self.channel

    def _make_layout(self) -> ObservationLayout:
        return observation_layout(self.channel)

    def _run_step(self, action: np.ndarray) -> dict[str, Any]:
        """One block of the clock trot with the action's swing parameters."""
        block = self.gait.advance(action_to_swing_params(action.reshape(4, N_SWING_PARAMS),
                                                         self.trot), self.ticks_per_step)
        record = self._robot.track(block.q_des, block.dq_des)
        self._record = record
        self._estimate = self.estimator.run(record.sensor_block())
        self._block_swing = block.swing
        self._swing = block.swing[-1]
        return {"base_contact": bool(record.base_contact.any()),
                "joint_work": float(np.abs(record.applied_torque * record.true_dq).sum()
                                    / self.control_hz),
                "peak_foot_force": record.foot_normal.max(axis=0)}

    def _observe_extra(self, obs: np.ndarray) -> None:
        """The impact channel; only ``"true"`` reads PyBullet."""
        layout, record = self.layout, self._record
        if self.channel.startswith("estimated"):
            est = self._estimate
            obs[layout["impact_force"]] = est.force[-1].ravel()
            obs[layout["impact_flag"]] = est.detected[-1]
            if "impact_force_std" in layout:
                obs[layout["impact_force_std"]] = est.force_std[-1].ravel()
        elif self.channel == "true":
            force = self._robot.contacts(foot_force=True).foot_force
            obs[layout["impact_force"]] = force.ravel()
            obs[layout["impact_flag"]] = record.foot_normal[-1] >= CONTACT_THRESHOLD
