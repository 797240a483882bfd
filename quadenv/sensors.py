"""The sensors a legged robot really has: joint encoders, the driver's current sense and a
base IMU, with their resolution, noise, per-episode biases, lag and (optional) faults.

Per control tick (1 kHz), read at the tick's start, before the physics step:

* encoders: an absolute encoder on each motor shaft, seen through the gear, so the joint
  angle comes in steps of 2 pi / (2^bits * N); the velocity is what a driver computes, the
  backward difference of that angle over the tick, low-passed (first order). The PD law
  runs on these readings, as a real robot's controller does;
* current sense: the driver's reading of the true current with its ``DriverNoise`` (the
  paper's +-10 % uniform relative noise and a 0.02 A floor), a per-episode per-joint offset,
  then an ADC (bits over +-range A, clipped at the rails), optionally one tick late;
* IMU at the base: gyro (body-frame rate, rad/s) and accelerometer (body-frame specific
  force R^T (a - g), m/s^2, g = (0, 0, -9.81), so a resting body reads (0, 0, +9.81); a is
  the base acceleration over the previous step, from PyBullet's base velocity), each with
  white noise and a per-episode bias; a complementary filter turns them into roll and pitch
  (the gravity direction propagated with the gyro, pulled towards the accelerometer).

Faults (``SensorFaults``, off by default): a dropped sample (the joint's encoder + current
sample of a tick is lost: the driver reports the last pair again and flags it), a stuck
encoder (the angle reading freezes, unflagged: a driver cannot tell), a saturated current
reading (the sample sits at the ADC rail, flagged as any reading at a rail is).

``SensorModel`` holds one robot's sensor state (it persists across ``Quadruped.track``
calls, so blocks of one tick read the same as one long block) and draws its per-episode
offsets and biases from the robot's generator when the robot is built; the per-tick noise
comes from two streams seeded from that generator, drawn one row per tick, so the readings
do not depend on how the ticks are split into blocks, and turning a fault on leaves every
noise draw as it was. The compiled code is in ``quadenv.kernels`` (``encoder_tick``,
``sense_currents``, ``sense_imu``); ``TrackRecord`` carries the readings and the truth.

Units: rad, rad/s, A, m/s^2, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadenv import kernels
from quadenv.kernels import FAULT_DROPPED, FAULT_SATURATED, FAULT_STUCK
from quadenv.motor import DriverNoise

GRAVITY = 9.81  # m/s^2, as the scene's (``Scene.reset``)
DRAW_CHUNK = 512  # ticks of sensor noise drawn at a time (``SensorModel.draw``)
NOISE_KINDS = {"uniform_relative": 0, "gaussian": 1, "none": 2}

__all__ = ["FAULT_DROPPED", "FAULT_SATURATED", "FAULT_STUCK", "GRAVITY", "SensorFaults",
           "SensorModel", "SensorParams", "TYPICAL_FAULTS", "estimator_inputs"]


@dataclass(frozen=True)
class SensorFaults:
    """Sensor faults, per joint (all zero by default: no faults).

    Attributes:
        dropout_probability: probability that a tick's encoder + current sample of a joint is
            lost (a bus frame dropped or late), per joint and tick. The driver reports the
            last pair again and flags the sample (``TrackRecord.sample_valid`` False).
            ``TYPICAL_FAULTS``: 1e-3, about one frame in a thousand lost on a loaded CAN or
            EtherCAT bus at 1 kHz.
        stuck_rate: rate at which a joint's encoder sticks, per joint and second (a Poisson
            process: probability rate * dt per tick). While stuck the angle reading holds
            its last value, unflagged (the driver cannot tell), so the velocity reading
            decays to zero and jumps when the encoder recovers. ``TYPICAL_FAULTS``: 0.01 /s
            (once in ~25 s of walking on one of the 8 joints).
        stuck_duration: how long a stuck encoder holds, s; default 0.02 s, about the
            start-up time of a magnetic encoder IC (~10 ms for an AS5047-class chip) after
            a brown-out reset, plus the driver's retry.
        saturation_probability: probability that a current sample is driven to the ADC's
            rail (a glitch on the shunt amplifier), per joint and tick; flagged like any
            reading at a rail. ``TYPICAL_FAULTS``: 1e-4.
    """

    dropout_probability: float = 0.0
    stuck_rate: float = 0.0
    stuck_duration: float = 0.02
    saturation_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dropout_probability", "saturation_probability"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"SensorFaults.{name} must be in [0, 1], got {value}")
        if not (math.isfinite(self.stuck_rate) and self.stuck_rate >= 0):
            raise ValueError(f"SensorFaults.stuck_rate must be finite and >= 0 /s, got "
                             f"{self.stuck_rate}")
        if not (math.isfinite(self.stuck_duration) and self.stuck_duration > 0):
            raise ValueError(f"SensorFaults.stuck_duration must be > 0 s, got "
                             f"{self.stuck_duration}")

    @property
    def any(self) -> bool:
        """Whether any fault can happen."""
        return (self.dropout_probability > 0 or self.stuck_rate > 0
                or self.saturation_probability > 0)


TYPICAL_FAULTS = SensorFaults(dropout_probability=1e-3, stuck_rate=0.01,
                              saturation_probability=1e-4)
"""The documented fault rates of ``SensorFaults`` (a robot in the field, not a bench)."""


@dataclass(frozen=True)
class SensorParams:
    """The robot's sensors (``quadenv.sensors``). ``None`` anywhere a ``SensorParams`` is
    taken means ideal sensors: the simulator's exact state (and the driver's noise only).

    Attributes:
        encoder_bits: resolution of the absolute encoder on the motor shaft, bits per motor
            turn; the joint angle steps by 2 pi / (2^bits * gear_ratio) rad. Default 14
            (16384 counts: AS5047 / MA730-class magnetic encoders common on BLDC drivers);
            through the 9:1 gear a step of 4.26e-5 rad at the joint. None: exact angle
            (for tests and ablations).
        velocity_cutoff_hz: cut-off of the first-order low-pass on the backward difference
            of the angle reading, Hz. Default 200 Hz: the raw difference of a 14-bit angle
            jumps by one step / dt = 0.043 rad/s per count, and 200 Hz keeps that near the
            floor while passing the swing's content (<= 20 Hz). It costs lag: on a velocity
            ramp the reading trails by dt/2 (the difference) + dt (1 - a) / a (the filter,
            a = 1 - exp(-2 pi f_c dt)) = 0.50 + 0.40 = 0.90 ms at 1 kHz
            (``velocity_lag``). None: the raw difference.
        velocity_range: full scale of the velocity reading, +-rad/s at the joint (the
            driver's fixed-point register saturates there); default 100 rad/s, 3x the
            motor's no-load speed at the joint (24 V / (k_t N) = 33 rad/s; walking peaks at
            ~27 rad/s). It bounds the spike a stuck encoder leaves when it recovers.
        current_adc_bits: resolution of the current ADC over +-current_range; default 12
            bits (a microcontroller's ADC), a step of 80 A / 4096 = 0.0195 A, about the
            driver's noise floor. None: no quantisation (still clipped at the rails).
        current_range: the ADC's full scale, +-A; default 40 A, the shunt amplifier sized
            for 1.6x the 25 A driver limit. A reading beyond is clipped to the rail and
            flagged (``TrackRecord.sample_valid``).
        current_offset_std: std of the per-episode, per-joint offset of the current
            reading, A; default 0.02 A, what is left of a shunt amplifier's offset after the
            driver's zero-current calibration at power-up.
        current_latency_ticks: 0 (default: the reading of tick k is reported at tick k) or
            1 (reported at tick k + 1, a driver that sends the previous period's sample).
        gyro_noise_std: gyro white noise, rad/s per 1 kHz sample; default 0.005 rad/s
            (BMI088-class: 0.014 deg/s/sqrt(Hz) over a ~500 Hz bandwidth).
        gyro_bias_range: per-episode gyro bias, U(-range, range) per axis, rad/s; default
            0.01 rad/s (0.6 deg/s: what is left of a BMI088-class zero-rate offset, +-1 deg/s,
            after a start-up calibration and over temperature).
        accel_noise_std: accelerometer white noise, m/s^2 per 1 kHz sample; default 0.05
            (BMI088-class: 160-190 ug/sqrt(Hz), 0.03-0.06 m/s^2 over a 400-1000 Hz
            bandwidth).
        accel_bias_range: per-episode accelerometer bias, U(-range, range) per axis, m/s^2;
            default 0.1 m/s^2 (~10 mg: a BMI088-class zero-g offset, +-20 mg, after a level
            calibration). It tilts the attitude estimate by up to 0.1 / 9.81 = 0.01 rad.
        attitude_time_constant: time constant tau of the complementary filter that turns
            gyro and accelerometer into roll and pitch, s. Per tick it rotates its estimate
            of the gravity direction (body frame) with the gyro and moves a share
            dt / (tau + dt) of the way towards the accelerometer's reading (0.001 at the
            default 1.0 s and 1 kHz); roll and pitch are that direction's tilt. Longer
            trusts the gyro more: a gyro bias b costs a tilt error up to ~ b * tau (0.01 rad
            at the defaults), while the trot's body accelerations at 2.5 Hz leak into the
            tilt attenuated ~16x. Measured on the flat nominal trot (3 seeds x 5 s), RMS error
            roll / pitch: tau 0.25 s 0.056 / 0.045 rad, 0.5 s 0.029 / 0.029, 1.0 s
            0.015 / 0.021, 2.0 s 0.010 / 0.019; an error of the estimate decays as
            exp(-t / tau), so 1.0 s is also quick enough to start from a wrong tilt.
        faults: the ``SensorFaults`` (none by default; ``TYPICAL_FAULTS`` for a field robot).
    """

    encoder_bits: int | None = 14
    velocity_cutoff_hz: float | None = 200.0
    velocity_range: float = 100.0
    current_adc_bits: int | None = 12
    current_range: float = 40.0
    current_offset_std: float = 0.02
    current_latency_ticks: int = 0
    gyro_noise_std: float = 0.005
    gyro_bias_range: float = 0.01
    accel_noise_std: float = 0.05
    accel_bias_range: float = 0.1
    attitude_time_constant: float = 1.0
    faults: SensorFaults = field(default_factory=SensorFaults)

    def __post_init__(self) -> None:
        for name in ("encoder_bits", "current_adc_bits"):
            bits = getattr(self, name)
            if bits is not None and not (isinstance(bits, int | np.integer) and 1 <= bits <= 32):
                raise ValueError(f"SensorParams.{name} must be an int in 1..32 or None, got "
                                 f"{bits!r}")
        if self.velocity_cutoff_hz is not None and not (
                math.isfinite(self.velocity_cutoff_hz) and self.velocity_cutoff_hz > 0):
            raise ValueError(f"SensorParams.velocity_cutoff_hz must be > 0 Hz or None, got "
                             f"{self.velocity_cutoff_hz}")
        if not self.velocity_range > 0:
            raise ValueError(f"SensorParams.velocity_range must be > 0 rad/s, got "
                             f"{self.velocity_range}")
        if not self.current_range > 0:
            raise ValueError(f"SensorParams.current_range must be > 0 A, got "
                             f"{self.current_range}")
        if self.current_latency_ticks not in (0, 1):
            raise ValueError(f"SensorParams.current_latency_ticks must be 0 or 1, got "
                             f"{self.current_latency_ticks!r}")
        for name in ("current_offset_std", "gyro_noise_std", "gyro_bias_range",
                     "accel_noise_std", "accel_bias_range"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SensorParams.{name} must be finite and >= 0, got {value}")
        if not (math.isfinite(self.attitude_time_constant) and self.attitude_time_constant > 0):
            raise ValueError(f"SensorParams.attitude_time_constant must be > 0 s, got "
                             f"{self.attitude_time_constant}")
        if not isinstance(self.faults, SensorFaults):
            raise TypeError(f"SensorParams.faults must be a SensorFaults, got "
                            f"{type(self.faults).__name__}")

    def angle_step(self, gear_ratio: float) -> float:
        """Joint-angle step of the encoder, rad (0 for an exact angle)."""
        if self.encoder_bits is None:
            return 0.0
        return 2.0 * math.pi / (2 ** self.encoder_bits * gear_ratio)

    def velocity_alpha(self, dt: float) -> float:
        """Gain per tick of the velocity low-pass, a = 1 - exp(-2 pi f_c dt) (1: none)."""
        if self.velocity_cutoff_hz is None:
            return 1.0
        return 1.0 - math.exp(-2.0 * math.pi * self.velocity_cutoff_hz * dt)

    def velocity_lag(self, dt: float) -> float:
        """Lag of the velocity reading behind a velocity ramp, s: dt/2 from the backward
        difference plus dt (1 - a) / a from the low-pass."""
        alpha = self.velocity_alpha(dt)
        return dt / 2 + dt * (1.0 - alpha) / alpha

    @property
    def current_step(self) -> float:
        """Current ADC step, A (0 without quantisation)."""
        if self.current_adc_bits is None:
            return 0.0
        return 2.0 * self.current_range / 2 ** self.current_adc_bits

    def attitude_gain(self, dt: float) -> float:
        """Share of the accelerometer's tilt taken per tick, dt / (tau + dt)."""
        return dt / (self.attitude_time_constant + dt)


class SensorModel:
    """One robot's sensors: parameters, per-episode offsets and biases, and state.

    Built by ``Quadruped`` (``sensors=``); ``rng`` is the robot's generator: the offsets
    and biases come from it at construction, then the seeds of the two per-tick noise
    streams. ``noise`` is the driver's current noise (its ``DriverNoise``). With
    ``params=None`` the sensors are ideal (``ideal`` True): nothing is drawn, the IMU
    readings are exact, and ``Quadruped.track`` reads the simulator's joint state and the
    driver's noisy current as it always did.

    Attributes:
        params: the ``SensorParams`` (None: ideal).
        record: the 0-d ``kernels.SENSOR_RECORD`` the compiled code reads.
        current_offset: (legs, 2) A; gyro_bias, accel_bias: (3,) rad/s, m/s^2.
    """

    def __init__(self, params: SensorParams | None, noise: DriverNoise, gear_ratio: float,
                 dt: float, rng: np.random.Generator, legs: int = 4) -> None:
        self.params, self.noise, self.dt, self.legs = params, noise, float(dt), legs
        self.ideal = params is None
        p = SensorParams() if params is None else params
        faults = p.faults
        code_high = 2.0 ** (p.current_adc_bits - 1) - 1 if p.current_adc_bits else 0.0
        self.record = kernels.make_record(
            kernels.SENSOR_RECORD, dt=dt, angle_step=p.angle_step(gear_ratio),
            velocity_alpha=p.velocity_alpha(dt), velocity_range=p.velocity_range,
            noise_kind=NOISE_KINDS[noise.kind],
            noise_level=noise.level, noise_floor=noise.floor_std,
            current_step=p.current_step, current_range=p.current_range,
            code_low=-code_high - 1.0, code_high=code_high,
            current_latency=p.current_latency_ticks, gyro_noise=p.gyro_noise_std,
            accel_noise=p.accel_noise_std, gravity=GRAVITY,
            attitude_gain=p.attitude_gain(dt),
            dropout_probability=faults.dropout_probability,
            stuck_probability=min(1.0, faults.stuck_rate * dt),
            stuck_ticks=max(1, round(faults.stuck_duration / dt)),
            saturation_probability=faults.saturation_probability)
        self.encoder_state = np.zeros((kernels.ENCODER_STATE_ROWS, legs, 2))
        self.current_state = np.zeros((kernels.CURRENT_STATE_ROWS, legs, 2))
        self.imu_state = np.zeros(kernels.IMU_STATE_SIZE)
        if self.ideal:
            self.current_offset, self.gyro_bias, self.accel_bias = (
                np.zeros((legs, 2)), np.zeros(3), np.zeros(3))
            self.bias = np.zeros(6)
            self._uniform = self._normal = None
            return
        self.current_offset = rng.normal(0.0, p.current_offset_std, (legs, 2))
        self.gyro_bias = rng.uniform(-p.gyro_bias_range, p.gyro_bias_range, 3)
        self.accel_bias = rng.uniform(-p.accel_bias_range, p.accel_bias_range, 3)
        self.bias = np.concatenate([self.gyro_bias, self.accel_bias])
        uniform_seed, normal_seed = np.random.SeedSequence(
            int(rng.integers(0, 2**63))).spawn(2)
        self._uniform = np.random.default_rng(uniform_seed)
        self._normal = np.random.default_rng(normal_seed)
        self._uniforms = np.empty((0, kernels.UNIFORM_CHANNELS, legs, 2))
        self._normals = np.empty((0, kernels.NORMAL_COLUMNS))
        self._next_row = 0

    def reset_encoders(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Start the encoders at joint state (q, dq) (legs, 2), as if the driver had been
        running: the last reading quantise(q - dq dt), the filtered velocity dq, the last
        reported pair (quantise(q), dq), no encoder stuck."""
        step = self.record["angle_step"][()]
        s = self.encoder_state
        s[kernels.ENC_RAW] = kernels.quantise(np.asarray(q, float) - np.asarray(dq, float)
                                              * self.dt, step)
        s[kernels.ENC_VELOCITY] = dq
        s[kernels.ENC_Q_OUT] = kernels.quantise(np.asarray(q, float), step)
        s[kernels.ENC_DQ_OUT] = dq
        s[kernels.ENC_STUCK_ANGLE] = 0.0
        s[kernels.ENC_STUCK_LEFT] = 0.0

    def start_imu(self, linear_velocity: np.ndarray) -> None:
        """The base velocity (3,) m/s, world frame, before the first tick (the accelerometer
        differences against it)."""
        self.imu_state[kernels.IMU_VX:kernels.IMU_VZ + 1] = linear_velocity
        self.imu_state[kernels.IMU_V_PRIMED] = 1.0

    def draw(self, ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``ticks`` rows of per-tick variates: uniforms (ticks,
        ``kernels.UNIFORM_CHANNELS``, legs, 2) and standard normals (ticks,
        ``kernels.NORMAL_COLUMNS``), one row per tick from each stream (drawn ahead in
        chunks of ``DRAW_CHUNK`` ticks: the same numbers as row by row, at less cost)."""
        if self.ideal:
            raise RuntimeError("ideal sensors draw no noise")
        start = self._next_row
        if start + ticks > self._uniforms.shape[0]:
            rows = max(ticks, DRAW_CHUNK)
            self._uniforms = np.concatenate([self._uniforms[start:], self._uniform.random(
                (rows, kernels.UNIFORM_CHANNELS, self.legs, 2))])
            self._normals = np.concatenate([self._normals[start:], self._normal.standard_normal(
                (rows, kernels.NORMAL_COLUMNS))])
            start = 0
        self._next_row = start + ticks
        return self._uniforms[start:start + ticks], self._normals[start:start + ticks]

    # Block helpers: the same kernels as ``Quadruped.track`` runs, on given true values (for
    # logs, tests and ablations; they advance the state like ``track`` does).

    def read_encoders(self, true_q: np.ndarray, uniforms: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Encoder readings of the true angles (T, legs, 2) rad: (q, dq, fault mask)."""
        true_q = np.ascontiguousarray(true_q, dtype=float)
        if uniforms is None:
            uniforms, _ = self.draw(true_q.shape[0])
        q, dq = np.empty_like(true_q), np.empty_like(true_q)
        faults = np.zeros(true_q.shape, np.uint8)
        kernels.encoder_block(true_q, q, dq, uniforms, faults, self.encoder_state, self.record)
        return q, dq, faults

    def read_currents(self, current: np.ndarray, faults: np.ndarray | None = None,
                      draws: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Current readings of the true current (T, legs, 2) A: (reading A, valid). ``faults``
        (the encoder's mask; updated in place with ``FAULT_SATURATED``) marks dropped
        samples."""
        current = np.ascontiguousarray(current, dtype=float)
        uniforms, normals = self.draw(current.shape[0]) if draws is None else draws
        faults = np.zeros(current.shape, np.uint8) if faults is None else faults
        measured, valid = np.empty_like(current), np.empty(current.shape, bool)
        kernels.sense_currents(current, uniforms, normals, self.current_offset, faults,
                               self.current_state, self.record, measured, valid)
        return measured, valid

    def read_imu(self, linear: np.ndarray, angular: np.ndarray, orientation: np.ndarray,
                 normals: np.ndarray | None = None, ideal: bool = False) -> dict[str, np.ndarray]:
        """IMU readings from the base's world-frame ``linear`` (T, 3) m/s and ``angular``
        (T, 3) rad/s velocity and ``orientation`` (T, 4) quaternions (x, y, z, w): a dict of
        gyro, accel, attitude (the readings; exact with ``ideal`` or ideal sensors) and
        true_gyro, true_accel, true_attitude."""
        base = np.concatenate([np.asarray(linear, dtype=float).reshape(-1, 3),
                               np.asarray(angular, dtype=float).reshape(-1, 3),
                               np.asarray(orientation, dtype=float).reshape(-1, 4)], axis=1)
        n = base.shape[0]
        ideal = ideal or self.ideal
        if normals is None:
            normals = (np.zeros((n, kernels.NORMAL_COLUMNS)) if ideal else self.draw(n)[1])
        imu, attitude = np.empty((kernels.IMU_ROWS, n, 3)), np.empty((2, n, 2))
        kernels.sense_imu(base, normals, self.bias, self.imu_state, self.record, ideal, imu,
                          attitude)
        return {"gyro": imu[kernels.IMU_GYRO], "accel": imu[kernels.IMU_ACCEL],
                "true_gyro": imu[kernels.IMU_TRUE_GYRO],
                "true_accel": imu[kernels.IMU_TRUE_ACCEL], "attitude": attitude[0],
                "true_attitude": attitude[1]}


def estimator_inputs(q: np.ndarray, dq: np.ndarray, measured_current: np.ndarray,
                     sample_valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, dq, measured_current) with NaN where ``sample_valid`` is False, all (T, legs, 2):
    how ``estimator.pipeline.ImpactEstimator`` takes missing data (a leg with a NaN q or dq
    holds its state and fuses nothing; a joint with a NaN reading runs the prediction only).
    A flagged sample is missing whole: a dropped one lost its encoder pair and its current,
    and a reading at the rail says nothing of the current (its encoder pair is dropped too,
    which costs the leg one tick of holding)."""
    bad = ~np.asarray(sample_valid, dtype=bool)
    if not bad.any():
        return q, dq, measured_current
    return tuple(np.where(bad, np.nan, np.asarray(a, dtype=float))  # type: ignore[return-value]
                 for a in (q, dq, measured_current))
