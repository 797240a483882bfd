"""Seeded swing scenarios against terrain, recorded for offline estimator evaluation.

An episode hangs the robot (fixed base) above four terrain patches, one under each leg, and
swings every leg once from A to B at the same time, then holds B. The kinds:

* ``contact`` (the paper's experiment): B lies below the patch's surface (the paper's end
  point 460 mm below the hip, lower than the ground), and with probability
  ``p_obstacle`` a box stands in the swing path at a random position and height;
* ``gentle``: B only 2-15 mm below the surface and no obstacles: the foot arrives almost at
  rest (but PyBullet's rigid contact still puts tens of N on the first tick);
* ``soft``: the paper experiment on compliant ground and obstacles (contact stiffness
  3-20 kN/m, like soil or a rubber mat): the force ramps up over milliseconds instead of
  jumping, which is what tests detection delay and sensitivity;
* ``free``: the same swings with the terrain far below: nothing is touched (false alarms);
* ``trot_contact``, ``trot_soft``, ``trot_free``: ``contact``, ``soft`` and ``free`` at trot
  speed, swings of 0.15-0.30 s (the env's trot swing lasts 0.2 s; the others last 0.3-0.7 s),
  every other range unchanged.

Every episode runs at a control (= physics) rate, ``control_hz`` (default the envs',
``quadenv.rates.CONTROL_RATE_HZ``): one PyBullet step per tick, ``Scene(time_step=1 /
control_hz)``; the episode keeps its tick (``Scenario.time_step``).

Each tick records what a real robot would log (q, dq, measured current) and PyBullet's ground
truth (normal force on each leg's links, the foot's contact force vector).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from estimator.body import BodyFeatureStream
from estimator.kinematics import forward_kinematics, inverse_kinematics, knee_position
from quadenv.motor import DriverNoise
from quadenv.rates import CONTROL_RATE_HZ
from quadenv.robot import LEG_NAMES, Quadruped, Scene
from quadenv.sensors import SensorParams
from quadenv.swing import SwingTrajectory, joint_targets

HIP_HEIGHT = 1.0  # m above the world floor; the terrain patches are placed relative to it
ROBOT_SENSORS = SensorParams()  # the env's default sensors: what the robot reads
HOLD_AFTER_SWING = 0.15  # s spent pressing towards B after the swing (the paper kept moving)
# s held at A before the swing, not recorded: the joints are placed at A with no current, so
# without it the first ticks are the leg sagging under its weight while the model sees no
# acceleration yet (a startup artefact, not a swing; a robot reaches A by walking there).
SETTLE_BEFORE_SWING = 0.1


@dataclass(frozen=True)
class ScenarioConfig:
    """Random ranges of one episode (m, s), all relative to the hip."""

    ground_depth: tuple[float, float] = (0.40, 0.44)  # patch surface below the hip
    end_depth: float = 0.46  # B below the hip: under the ground, as in the paper
    start_height: tuple[float, float] = (0.045, 0.07)  # foot centre above ground (r 0.02)
    start_x: tuple[float, float] = (-0.13, -0.05)
    end_x: tuple[float, float] = (0.04, 0.12)
    clearance: tuple[float, float] = (0.04, 0.10)
    duration: tuple[float, float] = (0.3, 0.7)
    p_obstacle: float = 0.5
    obstacle_width: tuple[float, float] = (0.03, 0.08)
    obstacle_height: tuple[float, float] = (0.02, 0.12)  # above the patch surface
    free_drop: float = 0.35  # how much lower the terrain sits in a contact-free episode
    stiffness: tuple[float, float] | None = None  # N/m; None: PyBullet's rigid contact
    damping: float = 5.0  # N*s/m, with ``stiffness``


# B 2-15 mm below the surface (foot radius 0.02 m): touchdown at the end of the minimum-jerk swing.
GENTLE = ScenarioConfig(ground_depth=(0.465, 0.478), p_obstacle=0.0)
SOFT = ScenarioConfig(stiffness=(3e3, 2e4))
# Trot speed: the env's trot swings last 0.2 s; the no-load data's swings last 0.25-0.8 s.
TROT_DURATION = (0.15, 0.30)
TROT = ScenarioConfig(duration=TROT_DURATION)
TROT_SOFT = ScenarioConfig(duration=TROT_DURATION, stiffness=SOFT.stiffness)
PRESETS = {"contact": ScenarioConfig(), "gentle": GENTLE, "soft": SOFT, "free": ScenarioConfig(),
           "trot_contact": TROT, "trot_soft": TROT_SOFT, "trot_free": TROT}
FREE_KINDS = ("free", "trot_free")  # the terrain sits ``free_drop`` lower: no contact
Kind = Literal["contact", "gentle", "soft", "free", "trot_contact", "trot_soft", "trot_free"]


@dataclass
class Scenario:
    """One recorded episode. Arrays are (ticks, 4, ...) over legs ``LEG_NAMES``.

    Attributes:
        q: joint angles, (T, 4, 2) rad, as the robot's sensors read them (so are dq, ddq
            and measured_current).
        dq: joint velocities, (T, 4, 2) rad/s.
        ddq: joint accelerations (backward difference), (T, 4, 2) rad/s^2.
        current: the true motor current, (T, 4, 2) A.
        measured_current: the driver's current reading, (T, 4, 2) A.
        body: the IMU's per-leg features (``estimator.body``), (T, 4, 4): the hung body at
            rest, up to the IMU's noise and bias.
        normal_force: total normal force on any link of each leg, (T, 4) N.
        foot_force: contact force on the foot in the leg plane (x, z), (T, 4, 2) N.
        gyro, accel: the base IMU's readings, (T, 3) rad/s and m/s^2 (specific force).
        hip_offsets: the hips in the body frame, (4, 3) m.
        swing_ticks: swing length per leg, (4,) ticks; the window is swing + hold.
        obstacle: per leg, (x_center, width, top) of the obstacle in the hip frame, or NaN.
        kind: a ``PRESETS`` key.
        seed: the episode seed.
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    current: np.ndarray
    measured_current: np.ndarray
    body: np.ndarray
    normal_force: np.ndarray
    foot_force: np.ndarray
    swing_ticks: np.ndarray
    window_ticks: np.ndarray
    obstacle: np.ndarray
    ground_depth: np.ndarray
    kind: str
    seed: int
    time_step: float = 1.0 / CONTROL_RATE_HZ  # s: one control (= physics) tick
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None
    hip_offsets: np.ndarray | None = None


def run_scenario(
    seed: int,
    kind: Kind,
    config: ScenarioConfig | None = None,
    noise: DriverNoise | None = None,
    sensors: SensorParams | None = ROBOT_SENSORS,
    control_hz: float = CONTROL_RATE_HZ,
) -> Scenario:
    """Simulate one episode; everything random comes from ``seed``.

    ``noise``: the driver's current-measurement noise (default: ``DriverNoise()``). The
    reading does not feed back into the physics, so ``DriverNoise("none", 0.0, 0.0)`` gives
    the same swing with ``measured_current`` equal to the true current (up to the current
    sensor's ADC and offset). ``sensors``: the robot's (default: the env's); None: exact.
    ``control_hz``: the control (= physics) rate, Hz; every time of the config is in s.
    """
    if kind not in PRESETS:
        raise ValueError(f"kind must be one of {sorted(PRESETS)}, got {kind!r}")
    if config is None:
        config = PRESETS[kind]
    rng = np.random.default_rng(seed)
    with Scene(time_step=1.0 / control_hz) as scene:
        robot = Quadruped(
            scene, np.random.default_rng(rng.integers(2**63)),
            base_position=(0.0, 0.0, HIP_HEIGHT), fixed_base=True, noise=noise,
            sensors=sensors,
        )
        hips = robot.hip_offsets
        swings, obstacles, depths = [], np.full((4, 3), np.nan), np.zeros(4)
        for leg in range(len(LEG_NAMES)):
            depth = rng.uniform(*config.ground_depth)
            depths[leg] = depth
            start = np.array([rng.uniform(*config.start_x),
                              -depth + rng.uniform(*config.start_height)])
            end = np.array([rng.uniform(*config.end_x), -config.end_depth])
            swing = SwingTrajectory(start, end, rng.uniform(*config.clearance),
                                    rng.uniform(*config.duration))
            swings.append(swing)
            drop = config.free_drop if kind in FREE_KINDS else 0.0
            compliance = {}
            if config.stiffness is not None:
                compliance = {"stiffness": rng.uniform(*config.stiffness),
                              "damping": config.damping}
            _add_patch(scene, hips[leg], depth + drop, **compliance)
            if rng.random() < config.p_obstacle:
                obstacle = _place_obstacle(rng, config, swing, depth, robot.geometry)
                if obstacle is not None and kind not in FREE_KINDS:
                    obstacles[leg] = obstacle
                    _add_obstacle(scene, hips[leg], *obstacle, depth, **compliance)
        swing_ticks = np.array([int(round(s.duration / scene.time_step)) for s in swings])
        hold = int(round(HOLD_AFTER_SWING / scene.time_step))
        window = swing_ticks + hold
        n_ticks = int(window.max())
        q0 = np.stack([inverse_kinematics(s.start, robot.geometry) for s in swings])
        robot.reset_joints(q0)
        settle = max(1, int(round(SETTLE_BEFORE_SWING / scene.time_step)))
        record = robot.track(np.repeat(q0[None], settle, axis=0), np.zeros((settle, 4, 2)))
        body_stream = BodyFeatureStream(hips, scene.time_step)
        body_stream(record.imu_gyro, record.imu_accel)  # the settle primes its history
        prev_dq = record.dq[-1]
        rec = {k: np.zeros((n_ticks, 4, 2)) for k in ("q", "dq", "ddq", "current",
                                                       "measured_current", "foot_force")}
        normal = np.zeros((n_ticks, 4))
        body = np.zeros((n_ticks, 4, 4))
        imu = {"gyro": np.zeros((n_ticks, 3)), "accel": np.zeros((n_ticks, 3))}
        for tick in range(n_ticks):
            t = tick * scene.time_step
            targets = [joint_targets(*s.foot(t), robot.geometry) for s in swings]
            q_des = np.stack([d[0] for d in targets])
            dq_des = np.stack([d[1] for d in targets])
            record = robot.track(q_des[None], dq_des[None])  # a block of one tick
            q, dq = record.q[0], record.dq[0]
            rec["q"][tick], rec["dq"][tick] = q, dq
            rec["ddq"][tick] = (dq - prev_dq) / scene.time_step
            prev_dq = dq
            rec["current"][tick] = record.current[0]
            rec["measured_current"][tick] = record.measured_current[0]
            body[tick] = body_stream(record.imu_gyro, record.imu_accel)[0]
            imu["gyro"][tick], imu["accel"][tick] = record.imu_gyro[0], record.imu_accel[0]
            contact = robot.contacts(foot_force=True)
            normal[tick], rec["foot_force"][tick] = contact.leg_normal, contact.foot_force
    return Scenario(
        normal_force=normal, swing_ticks=swing_ticks, window_ticks=window, obstacle=obstacles,
        ground_depth=depths, kind=kind, seed=seed, body=body, time_step=scene.time_step,
        hip_offsets=hips, **imu, **rec,
    )


def _place_obstacle(
    rng: np.random.Generator, config: ScenarioConfig, swing: SwingTrajectory, depth: float,
    geometry, attempts: int = 20,
) -> tuple[float, float, float] | None:
    """(x_center, width, top) of a box in the swing path that the leg at A does not touch."""
    start, end = np.asarray(swing.start), np.asarray(swing.end)
    q0 = inverse_kinematics(start, geometry)
    knee, foot = knee_position(q0, geometry), forward_kinematics(q0, geometry)
    s = np.linspace(0.0, 1.0, 21)[:, None]
    leg_points = np.concatenate([s * knee, knee + s * (foot - knee)])  # thigh and shank
    clearance = 0.035  # link half-thickness / foot radius plus margin, m
    for _ in range(attempts):
        width = rng.uniform(*config.obstacle_width)
        lo, hi = start[0] + 0.5 * width + 0.03, end[0] - 0.5 * width - 0.03
        x_center = rng.uniform(lo, max(lo, hi))
        top = -depth + rng.uniform(*config.obstacle_height)
        inside = (np.abs(leg_points[:, 0] - x_center) <= 0.5 * width + clearance) & (
            leg_points[:, 1] <= top + clearance
        )
        if not inside.any():
            return float(x_center), float(width), float(top)
    return None


def _add_patch(scene: Scene, hip: np.ndarray, depth: float, **compliance: float) -> None:
    """A terrain block under one leg, surface ``depth`` m below the hip."""
    top = HIP_HEIGHT + hip[2] - depth
    half = np.array([0.22, 0.17, 0.5 * top])
    scene.add_box(np.array([hip[0], hip[1], 0.5 * top]), half, **compliance)


def _add_obstacle(scene: Scene, hip: np.ndarray, x_center: float, width: float,
                  top: float, depth: float, **compliance: float) -> None:
    """A box standing on the patch in the swing path, its top at ``top`` (hip frame, m)."""
    base = HIP_HEIGHT + hip[2] - depth
    height = top + depth
    center = np.array([hip[0] + x_center, hip[1], base + 0.5 * height])
    scene.add_box(center, np.array([0.5 * width, 0.08, 0.5 * height]), **compliance)
