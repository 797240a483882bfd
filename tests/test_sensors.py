"""The sensor model (``quadenv.sensors``): encoder resolution and velocity lag, the current
ADC, the IMU and its attitude filter, faults, and what the env and the estimator make of
them. Pure unit tests on ``SensorModel``; real PyBullet wherever a robot is involved."""

from __future__ import annotations

import dataclasses
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import quadenv  # noqa: F401  (registers the envs)
from estimator.pipeline import ImpactEstimator
from quadenv.env import QuadImpactEnv
from quadenv.motor import DriverNoise
from quadenv.rates import default_ticks_per_step
from quadenv.robot import Quadruped, Scene, TrackRecord
from quadenv.sensors import (
    FAULT_DROPPED,
    FAULT_SATURATED,
    FAULT_STUCK,
    GRAVITY,
    SensorFaults,
    SensorModel,
    SensorParams,
    estimator_inputs,
)
from quadenv.swing import SwingTrajectory, joint_targets

DT = 1e-3  # the sensor tests' rate; the free-swing alarms run at the env's too
QUIET = DriverNoise(kind="none", level=0.0, floor_std=0.0)
STANCE = np.tile([0.2, 1.2], (4, 1))


def model(params: SensorParams | None = None, noise: DriverNoise = QUIET, seed: int = 0
          ) -> SensorModel:
    """A ``SensorModel`` without a robot (default ``SensorParams()``; quiet driver)."""
    return SensorModel(params or SensorParams(), noise, gear_ratio=9.0, dt=DT,
                       rng=np.random.default_rng(seed))


# ------------------------------------------------------------------ encoders (pure)


def test_encoder_angle_is_quantised_to_one_motor_count_through_the_gear() -> None:
    step = 2 * math.pi / (16384 * 9)
    assert SensorParams().angle_step(9.0) == pytest.approx(step)
    sensors = model()
    sensors.reset_encoders(np.zeros((4, 2)), np.zeros((4, 2)))
    true_q = np.linspace(-1.0, 1.0, 2000)[:, None, None] + np.linspace(0, 0.1, 8).reshape(4, 2)
    q, _, faults = sensors.read_encoders(true_q)
    counts = q / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # whole counts
    assert np.abs(q - true_q).max() <= step / 2 + 1e-12
    assert len(np.unique(q[:, 0, 0])) > 1000  # a fine grid, not a coarse one
    assert not faults.any()
    exact = model(SensorParams(encoder_bits=None))
    exact.reset_encoders(np.zeros((4, 2)), np.zeros((4, 2)))
    np.testing.assert_array_equal(exact.read_encoders(true_q)[0], true_q)


def test_velocity_reading_lags_a_velocity_ramp_by_the_documented_lag() -> None:
    """q = a t^2 / 2: the backward difference reads a (t - dt/2) and the low-pass adds
    dt (1 - alpha) / alpha; 0.90 ms in all at the defaults."""
    params = SensorParams(encoder_bits=None)
    lag = params.velocity_lag(DT)
    alpha = 1 - math.exp(-2 * math.pi * 200.0 * DT)
    assert lag == pytest.approx(DT / 2 + DT * (1 - alpha) / alpha)
    assert lag == pytest.approx(0.898e-3, abs=1e-6)
    accel = 50.0  # rad/s^2
    t = np.arange(400) * DT
    true_q = np.broadcast_to((0.5 * accel * t**2)[:, None, None], (400, 4, 2))
    sensors = model(params)
    sensors.reset_encoders(np.zeros((4, 2)), np.zeros((4, 2)))
    _, dq, _ = sensors.read_encoders(true_q)
    settled = slice(50, None)  # the filter's transient (1 - alpha)^50 ~ 1e-27 has gone
    expected = np.broadcast_to((accel * (t[settled] - lag))[:, None, None], dq[settled].shape)
    np.testing.assert_allclose(dq[settled], expected, rtol=1e-9)
    # On a constant-velocity ramp the reading converges to the velocity itself, and with the
    # 14-bit encoder it stays within a count per tick of it.
    sensors = model()
    sensors.reset_encoders(np.zeros((4, 2)), np.full((4, 2), 2.0))
    _, dq, _ = sensors.read_encoders(np.broadcast_to((2.0 * t)[:, None, None], (400, 4, 2)))
    count_rate = SensorParams().angle_step(9.0) / DT  # 0.043 rad/s
    assert np.abs(dq - 2.0).max() < count_rate
    assert abs(dq[settled].mean() - 2.0) < 0.01 * count_rate
    raw = model(SensorParams(encoder_bits=None, velocity_cutoff_hz=None))
    assert raw.params.velocity_lag(DT) == pytest.approx(DT / 2)


# ------------------------------------------------------------------ current sense (pure)


def test_current_adc_resolution_and_rails() -> None:
    params = SensorParams(current_offset_std=0.0)
    step = 80.0 / 4096
    assert params.current_step == pytest.approx(step)
    current = np.broadcast_to(np.linspace(-50.0, 50.0, 5001)[:, None, None], (5001, 4, 2))
    reading, valid = model(params).read_currents(current)
    codes = reading / step
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
    inside = np.abs(current) < 40.0 - 2 * step  # below the top code
    assert np.abs(reading - current)[inside].max() <= step / 2 + 1e-12
    assert reading.min() == -40.0 and reading.max() == pytest.approx(40.0 - step)
    np.testing.assert_array_equal(valid, ~((reading == -40.0) | (reading >= 40.0 - step)))
    assert not valid[np.abs(current) > 40.0].any() and valid[inside].all()
    assert not np.isnan(reading).any()


def test_current_offset_and_noise_statistics() -> None:
    offsets = np.stack([model(seed=s).current_offset for s in range(400)])  # 3200 joints
    assert abs(offsets.mean()) < 0.002 and offsets.std() == pytest.approx(0.02, rel=0.06)
    assert model(seed=1).current_offset.shape == (4, 2)
    assert np.all(model(seed=1).current_offset == model(seed=1).current_offset)
    # The driver's noise (the paper's +-10 % uniform relative noise, a 0.02 A floor) comes
    # before the ADC: on 5 A the relative error spans +-10 %, widened by the floor (0.4 % std
    # here) and the ADC step (0.4 %).
    sensors = model(SensorParams(current_offset_std=0.0), noise=DriverNoise())
    reading, _ = sensors.read_currents(np.full((20000, 4, 2), 5.0))
    relative = reading / 5.0 - 1.0
    assert -0.125 < relative.min() < -0.098 and 0.098 < relative.max() < 0.125
    uniform_std = 0.2 / math.sqrt(12)  # U(-10 %, 10 %), with the floor and the step added
    assert relative.std() == pytest.approx(math.hypot(uniform_std, 0.004, 0.0039 / math.sqrt(12)),
                                           rel=0.02)
    assert abs(relative.mean()) < 0.002
    zero, _ = model(SensorParams(current_offset_std=0.0), noise=DriverNoise()).read_currents(
        np.zeros((20000, 4, 2)))
    assert zero.std() == pytest.approx(np.hypot(0.02, 80 / 4096 / math.sqrt(12)), rel=0.05)


def test_current_latency_reports_the_previous_tick() -> None:
    current = np.random.default_rng(3).normal(0.0, 5.0, (300, 4, 2))
    now, _ = model(noise=DriverNoise(), seed=9).read_currents(current)
    late_model = model(SensorParams(current_latency_ticks=1), noise=DriverNoise(), seed=9)
    late = np.concatenate([late_model.read_currents(current[k:k + 1])[0]
                           for k in range(300)])  # blocks of one: the state carries over
    np.testing.assert_array_equal(late[1:], now[:-1])
    np.testing.assert_array_equal(late[0], now[0])  # the first tick repeats its own sample


def test_bad_parameters_raise() -> None:
    for kwargs, message in (({"encoder_bits": 0}, "encoder_bits"),
                            ({"encoder_bits": 14.5}, "encoder_bits"),
                            ({"velocity_cutoff_hz": -1.0}, "velocity_cutoff_hz"),
                            ({"current_range": 0.0}, "current_range"),
                            ({"current_latency_ticks": 2}, "current_latency_ticks"),
                            ({"gyro_noise_std": -0.1}, "gyro_noise_std"),
                            ({"attitude_time_constant": 0.0}, "attitude_time_constant")):
        with pytest.raises(ValueError, match=message):
            SensorParams(**kwargs)
    with pytest.raises(ValueError, match="dropout_probability"):
        SensorFaults(dropout_probability=1.5)
    with pytest.raises(ValueError, match="stuck_duration"):
        SensorFaults(stuck_duration=0.0)
    with pytest.raises(TypeError, match="SensorFaults"):
        SensorParams(faults=0.1)  # type: ignore[arg-type]
    with Scene(time_step=DT) as scene, pytest.raises(TypeError, match="SensorParams"):
        Quadruped(scene, np.random.default_rng(0), sensors=SensorFaults())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="SensorParams"):
        QuadImpactEnv(sensors={"encoder_bits": 12})  # type: ignore[arg-type]


# ------------------------------------------------------------------ IMU (PyBullet)


def _hung(sensors: SensorParams | None, seed: int = 7, scene: Scene | None = None
          ) -> Quadruped:
    robot = Quadruped(scene, np.random.default_rng(seed), base_position=(0.0, 0.0, 1.5),
                      fixed_base=True, sensors=sensors)
    robot.reset_joints(STANCE)
    return robot


def _hold(robot: Quadruped, ticks: int):
    return robot.track(np.repeat(STANCE[None], ticks, 0), np.zeros((ticks, 4, 2)))


def test_imu_at_rest_reads_gravity_up_to_bias_and_noise() -> None:
    with Scene(time_step=DT) as scene:
        robot = _hung(SensorParams(), scene=scene)
        record = _hold(robot, 2000)
    sensors = robot.sensors
    np.testing.assert_allclose(record.true_accel, np.broadcast_to([0, 0, GRAVITY], (2000, 3)),
                               atol=1e-9)
    np.testing.assert_allclose(record.true_gyro, 0.0, atol=1e-9)
    n = len(record.imu_accel)
    # Mean within 5 standard errors of gravity + the episode's bias; std the white noise.
    accel_error = record.imu_accel.mean(0) - ([0, 0, GRAVITY] + sensors.accel_bias)
    assert np.all(np.abs(accel_error) < 5 * 0.05 / math.sqrt(n))
    assert np.abs(record.imu_accel.mean(0) - [0, 0, GRAVITY]).max() < 0.1 + 0.01
    np.testing.assert_allclose(record.imu_accel.std(0), 0.05, rtol=0.1)
    gyro_error = record.imu_gyro.mean(0) - sensors.gyro_bias
    assert np.all(np.abs(gyro_error) < 5 * 0.005 / math.sqrt(n))
    assert np.all(np.abs(sensors.gyro_bias) <= 0.01) and np.all(np.abs(sensors.accel_bias) <= 0.1)
    np.testing.assert_allclose(record.imu_gyro.std(0), 0.005, rtol=0.1)
    # Level at rest: the attitude filter reads the accelerometer bias's tilt, <= 0.1 / g.
    assert np.abs(record.attitude[-1]).max() < 0.1 / GRAVITY * math.sqrt(2) + 0.002
    np.testing.assert_array_equal(record.true_attitude, 0.0)


def test_attitude_filter_converges_to_the_true_tilt_of_a_tilted_hung_robot() -> None:
    roll, pitch = 0.2, -0.15
    with Scene(time_step=DT) as scene:
        robot = _hung(SensorParams(gyro_bias_range=0.0, accel_bias_range=0.0), scene=scene)
        _hold(robot, 1)  # the filter starts level ...
        quat = robot.client.getQuaternionFromEuler([roll, pitch, 0.4])
        robot.client.resetBasePositionAndOrientation(robot.body_id, [0, 0, 1.5], quat)
        record = _hold(robot, 5000)  # ... and the body is now tilted: 5 time constants
        truth = robot.base_state()[1]
    np.testing.assert_allclose(record.true_attitude[-1], truth[:2], atol=1e-9)  # PyBullet's
    np.testing.assert_allclose(record.true_attitude, np.broadcast_to([roll, pitch], (5000, 2)),
                               atol=1e-9)
    error = np.abs(record.attitude - record.true_attitude)
    assert error[0].max() > 0.9 * 0.15  # it started level
    tau = SensorParams().attitude_time_constant
    assert error[int(tau / DT)].max() < 0.45 * 0.2  # ~ exp(-1) of the start error
    assert error[-1].max() < 0.003, error[-1]  # 0.2 exp(-5) = 0.0013, plus the noise
    # The gravity it reads is rotated into the body: R^T (0, 0, g).
    expected = GRAVITY * np.array([-math.sin(pitch), math.sin(roll) * math.cos(pitch),
                                   math.cos(roll) * math.cos(pitch)])
    np.testing.assert_allclose(record.true_accel[-1], expected, atol=1e-9)


def test_a_falling_robot_reads_zero_specific_force() -> None:
    records = {}
    for name, sensors in (("ideal", None), ("sensed", SensorParams())):
        with Scene(time_step=DT) as scene:
            robot = Quadruped(scene, np.random.default_rng(0), base_position=(0.0, 0.0, 3.0),
                              sensors=sensors)
            robot.reset_joints(STANCE)
            records[name] = _hold(robot, 300)  # no ground: 0.3 s of free fall
    ideal, sensed = records["ideal"], records["sensed"]
    np.testing.assert_array_equal(ideal.true_accel[0], [0, 0, GRAVITY])  # before the drop
    np.testing.assert_allclose(ideal.true_accel[1:], 0.0, atol=1e-9)  # legs held exactly
    # On quantised encoders the PD law jiggles the legs a little; their reaction on the base
    # stays below 0.2 m/s^2, and the reading adds its bias (<= 0.1) and noise.
    assert np.abs(sensed.true_accel[1:]).max() < 0.2
    assert np.abs(sensed.imu_accel[50:].mean(0)).max() < 0.1 + 0.05


# ------------------------------------------------------------------ the robot's records


def test_ideal_sensors_read_the_simulator_exactly() -> None:
    with Scene(time_step=DT) as scene:
        robot = _hung(None, scene=scene)
        t = np.arange(200) * DT
        q_des = STANCE + 0.3 * np.sin(2 * np.pi * 3 * t)[:, None, None]
        record = robot.track(q_des, np.zeros_like(q_des))
    np.testing.assert_array_equal(record.q, record.true_q)
    np.testing.assert_array_equal(record.dq, record.true_dq)
    np.testing.assert_array_equal(record.imu_gyro, record.true_gyro)
    np.testing.assert_array_equal(record.attitude, record.true_attitude)
    assert record.sample_valid.all() and not record.faults.any()
    assert not np.array_equal(record.measured_current, record.current)  # the driver's noise


def test_the_pd_law_runs_on_the_encoder_readings() -> None:
    with Scene(time_step=DT) as scene:
        robot = _hung(SensorParams(), scene=scene)
        t = np.arange(300) * DT
        q_des = STANCE + 0.3 * np.sin(2 * np.pi * 3 * t)[:, None, None]
        record = robot.track(q_des, np.zeros_like(q_des))
    step = SensorParams().angle_step(9.0)
    assert 0 < np.abs(record.q - record.true_q).max() <= step / 2 + 1e-12
    assert np.abs(record.dq - record.true_dq).max() > 1e-3  # filtered, lagging
    from quadenv.swing import PDGains, pd_torque

    torque = pd_torque(q_des, np.zeros_like(q_des), record.q, record.dq, PDGains(),
                       robot.torque_limit)
    np.testing.assert_array_equal(record.commanded_torque, torque)


def test_same_seed_same_readings_in_any_blocks() -> None:
    """With faults on: two robots of one seed read the same, one tick at a time or in one
    block (the sensor state and the noise streams do not care how ticks are split)."""
    params = SensorParams(faults=SensorFaults(dropout_probability=0.05, stuck_rate=5.0,
                                              saturation_probability=0.02))
    t = np.arange(400) * DT
    q_des = STANCE + 0.3 * np.sin(2 * np.pi * 2 * t)[:, None, None]
    runs = []
    for block in (400, 1, 400):
        with Scene(time_step=DT) as scene:
            robot = _hung(params, seed=11, scene=scene)
            records = [robot.track(q_des[k:k + block], np.zeros_like(q_des[k:k + block]))
                       for k in range(0, 400, block)]
        joined = TrackRecord.concatenate(records)
        runs.append({f.name: getattr(joined, f.name) for f in dataclasses.fields(joined)})
    for name in runs[0]:
        np.testing.assert_array_equal(runs[0][name], runs[1][name], err_msg=name)
        np.testing.assert_array_equal(runs[0][name], runs[2][name], err_msg=name)
    assert (runs[0]["faults"] & FAULT_DROPPED).any() and (runs[0]["faults"] & FAULT_STUCK).any()
    with Scene(time_step=DT) as scene:
        other = _hold(_hung(params, seed=12, scene=scene), 400)
    assert not np.array_equal(other.imu_accel, runs[0]["imu_accel"][:400])


def test_estimator_inputs_mark_flagged_samples_missing() -> None:
    valid = np.ones((3, 4, 2), bool)
    valid[1, 2, 0] = False
    q, dq, current = (np.full((3, 4, 2), v) for v in (1.0, 2.0, 3.0))
    q_in, dq_in, current_in = estimator_inputs(q, dq, current, valid)
    for arr, value in ((q_in, 1.0), (dq_in, 2.0), (current_in, 3.0)):
        assert np.isnan(arr[1, 2, 0]) and np.isnan(arr).sum() == 1
        assert np.all(arr[valid] == value)
    assert q[1, 2, 0] == 1.0  # the record's arrays are left alone


# ------------------------------------------------------------------ faults in the env

FAULT_CASES = {
    "dropout": SensorFaults(dropout_probability=0.2),
    "stuck": SensorFaults(stuck_rate=20.0),
    "saturation": SensorFaults(saturation_probability=0.1),
    "all": SensorFaults(dropout_probability=0.1, stuck_rate=10.0, saturation_probability=0.05),
}


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_faults_at_high_rates_leave_no_nan_and_are_flagged(case) -> None:
    faults = FAULT_CASES[case]
    env = gym.make("QuadImpact-v0", sensors=SensorParams(faults=faults),
                   channel="estimated_with_std")
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    masks = []
    for _ in range(40):
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        record, estimate = env.unwrapped.last_block
        for name in ("q", "dq", "measured_current", "imu_gyro", "imu_accel", "attitude"):
            assert np.all(np.isfinite(getattr(record, name))), name
        for name in ("force", "force_magnitude", "force_std"):
            assert np.all(np.isfinite(getattr(estimate, name))), name
        for name, value in vars(estimate.detail).items():  # the estimator's own arrays
            assert np.all(np.isfinite(value)), name
        flagged = (record.faults & (FAULT_DROPPED | FAULT_SATURATED)) != 0
        np.testing.assert_array_equal(record.sample_valid, ~flagged)  # stuck: unflagged
        saturated = (record.faults & FAULT_SATURATED != 0) & (record.faults & FAULT_DROPPED == 0)
        np.testing.assert_allclose(np.abs(record.measured_current[saturated]), 40.0,
                                   atol=80 / 4096)
        masks.append(record.faults)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 12))
        if terminated or truncated:
            obs, _ = env.reset()
    assert np.all(np.isfinite(obs))
    masks = np.concatenate(masks)
    for bit, rate in ((FAULT_DROPPED, faults.dropout_probability),
                      (FAULT_SATURATED, faults.saturation_probability)):
        if rate:
            assert (masks & bit != 0).mean() == pytest.approx(rate, rel=0.2)
        else:
            assert not (masks & bit).any()
    if faults.stuck_rate:
        stuck = masks & FAULT_STUCK != 0
        expected = faults.stuck_rate * faults.stuck_duration  # share of stuck ticks, ~
        assert 0.5 * expected < stuck.mean() < 1.2 * expected
    env.close()


def test_a_stuck_encoder_holds_its_reading() -> None:
    params = SensorParams(faults=SensorFaults(stuck_rate=30.0, stuck_duration=0.02))
    with Scene(time_step=DT) as scene:
        robot = _hung(params, scene=scene)
        t = np.arange(1000) * DT
        q_des = STANCE + 0.2 * np.sin(2 * np.pi * 2 * t)[:, None, None]
        record = robot.track(q_des, np.zeros_like(q_des))
    stuck = record.faults & FAULT_STUCK != 0
    assert stuck.any() and record.sample_valid.all()
    for leg, joint in zip(*np.nonzero(stuck.any(axis=0)), strict=True):
        ticks = np.nonzero(stuck[:, leg, joint])[0]
        first = ticks[0]
        run = ticks[:np.argmax(np.diff(np.r_[ticks, -1]) != 1) + 1]
        assert len(run) == 20 or run[-1] == 999  # 20 ms, unless the block ended
        assert np.all(record.q[run, leg, joint] == record.q[first - 1, leg, joint])


def _free_swings(faults: SensorFaults, model: str = "extended", seconds: float = 3.0,
                 dt: float = DT):
    """A hung robot swings every leg in free air (0.3 s swings, 6 cm clearance) at the
    control period ``dt`` s; the shipped estimator (continuous, calibrated at the rate) runs
    on the helper's NaN-marked inputs in env-sized blocks (24-25 ms). Returns its detection
    flags (ticks, 4) and the samples' validity."""
    with Scene(time_step=dt) as scene:
        robot = _hung(SensorParams(faults=faults), seed=21, scene=scene)
        a, b = np.array([0.10, -0.38]), np.array([-0.10, -0.38])
        ticks_per_swing = round(0.3 / dt)
        block = default_ticks_per_step(1.0 / dt)
        q_start, _, _ = joint_targets(np.tile(a, (4, 1)), np.zeros((4, 2)), np.zeros((4, 2)),
                                      robot.geometry)
        robot.reset_joints(q_start)
        estimator = ImpactEstimator.from_pretrained(model=model, batch_shape=(4,), dt=dt)
        first = robot.track(q_start[None], np.zeros((1, 4, 2)))
        estimator.reset(first.q[0], first.dq[0])
        detected, valid = [], []
        for swing in range(round(seconds / 0.3)):
            start, end = (a, b) if swing % 2 == 0 else (b, a)
            traj = SwingTrajectory(np.tile(start, (4, 1)), np.tile(end, (4, 1)), 0.06,
                                   ticks_per_swing * dt)
            t = np.arange(ticks_per_swing) * dt
            pos, vel, acc = traj.foot(t[:, None, None])
            q_des, dq_des, _ = joint_targets(pos, vel, acc, robot.geometry)
            for chunk in range(0, ticks_per_swing, block):
                record = robot.track(q_des[chunk:chunk + block], dq_des[chunk:chunk + block])
                assert record.contact_points.max() == 0  # free air
                result = estimator.run(*record.estimator_inputs())
                assert np.all(np.isfinite(result.force))
                detected.append(result.detected)
                valid.append(record.sample_valid)
    return np.concatenate(detected), np.concatenate(valid)


RATES_DT = pytest.mark.parametrize("dt", [1e-3, 2e-3], ids=["1kHz", "500Hz"])


@RATES_DT
@pytest.mark.parametrize("model", ["extended", "paper"])
def test_free_swings_raise_no_false_alarm_on_the_sensor_readings(model, dt) -> None:
    detected, valid = _free_swings(SensorFaults(), model, dt=dt)
    assert valid.all()
    assert not detected.any(), f"{detected.sum(axis=0)} ticks flagged in free air"


@RATES_DT
def test_dropouts_raise_no_false_alarm_with_the_paper_model(dt) -> None:
    """The NaN-marked dropouts themselves cost nothing: the leg holds and fuses nothing."""
    detected, valid = _free_swings(SensorFaults(dropout_probability=0.02), "paper", dt=dt)
    assert (~valid).mean() == pytest.approx(0.02, rel=0.25)
    assert not detected.any(), f"{detected.sum(axis=0)} ticks flagged with 2 % dropouts"


@RATES_DT
def test_dropouts_raise_no_false_alarm_with_the_shipped_model(dt) -> None:
    detected, valid = _free_swings(SensorFaults(dropout_probability=0.02), dt=dt)
    assert (~valid).mean() == pytest.approx(0.02, rel=0.25)
    assert not detected.any(), f"{detected.sum(axis=0)} ticks flagged with 2 % dropouts"


# ------------------------------------------------------------------ the env's observation


def test_observations_are_the_last_ticks_readings() -> None:
    env = gym.make("QuadImpactFlat-v0")
    env.reset(seed=2)
    for _ in range(5):
        obs, *_ = env.step(np.zeros(12))
    unwrapped = env.unwrapped
    record, _ = unwrapped.last_block
    layout = unwrapped.layout
    as32 = lambda x: np.asarray(x, np.float32).ravel()  # noqa: E731
    np.testing.assert_array_equal(obs[layout["q"]], as32(record.q[-1]))
    np.testing.assert_array_equal(obs[layout["dq"]], as32(record.dq[-1]))
    np.testing.assert_array_equal(obs[layout["current"]], as32(record.measured_current[-1]))
    np.testing.assert_array_equal(obs[layout["angular_velocity"]], as32(record.imu_gyro[-1]))
    np.testing.assert_array_equal(obs[layout["orientation"]], as32(record.attitude[-1]))
    q_true, _ = unwrapped.robot.joint_state()
    assert not np.array_equal(obs[layout["q"]], as32(q_true))
    assert np.abs(record.attitude[-1] - record.true_attitude[-1]).max() < 0.06
    assert unwrapped.sensors == SensorParams()
    env.close()


def test_ideal_sensors_env_and_pickling_keep_the_sensors() -> None:
    ideal = gym.make("QuadImpactFlat-v0", sensors=None)
    ideal.reset(seed=2)
    ideal.step(np.zeros(12))
    record, _ = ideal.unwrapped.last_block
    np.testing.assert_array_equal(record.q, record.true_q)
    ideal.close()
    params = SensorParams(encoder_bits=12, current_latency_ticks=1,
                          faults=SensorFaults(dropout_probability=0.01))
    env = QuadImpactEnv(terrain="flat", sensors=params)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.sensors == params
    runs = []
    for e in (env, clone):
        obs = [e.reset(seed=3)[0]]
        obs += [e.step(np.zeros(12))[0] for _ in range(10)]
        runs.append(np.array(obs))
        e.close()
    np.testing.assert_array_equal(runs[0], runs[1])
