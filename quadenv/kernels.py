"""The actuator and the robot's sensors, written once, compiled with numba.

Each formula is one numba function over typed records: 0-d numpy record arrays of the dtypes
``MOTOR_RECORD``, ``GAIN_RECORD`` and ``SENSOR_RECORD``, read by field name (named tuples
would read the same but cost ~3 us more per call in numba's argument dispatch, per tick). The
same source compiles for scalars, inside the control tick ``actuate_tick`` (the hot path of
``Quadruped.track``), and for numpy arrays of any broadcastable shapes, through the thin
entry points ``motor.friction_torque``, ``motor.current_limits``, ``motor.motor_current``,
``motor.joint_torque``, ``motor.measure_current`` and ``swing.pd_torque``.

Units: rad, rad/s, N*m, A. The chain, per joint::

    PD torque, clipped to +-limit                                      [pd_law]
      -> driver current, clipped to the driver and back-EMF limits     [driver_current]
      -> torque reaching the joint = k_t * N * i - friction(omega)     [delivered_torque]
      -> driver reading = i * relative + additive (noise drawn before) [driver_reading]

With the sensor model (``quadenv.sensors``) the PD law reads the encoders instead of the
simulator's state (``sensed_actuate_tick``: ``encoder_tick`` then the chain above, whose
back-EMF and friction still see the true joint velocity), and the current and IMU readings
of a block are made after it (``sense_currents``, ``sense_imu``): neither feeds back into
the physics, so they need not run inside the tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MOTOR_RECORD = np.dtype([
    ("torque_per_amp", np.float64),  # N*m/A at the joint, k_t * N
    ("supply_voltage", np.float64),  # V
    ("resistance", np.float64),  # ohm
    ("current_limit", np.float64),  # A
    ("viscous_friction", np.float64),  # N*m*s/rad
    ("coulomb_friction", np.float64),  # N*m
    ("coulomb_smoothing", np.float64),  # rad/s
], align=True)
"""``motor.MotorParams`` as the compiled code reads it (``MotorParams.as_record()``)."""

GAIN_RECORD = np.dtype([
    ("kp", np.float64, (2,)),  # (hip, knee) stiffness, N*m/rad
    ("kd", np.float64, (2,)),  # (hip, knee) damping, N*m*s/rad
], align=True)
"""``swing.PDGains`` as the compiled code reads it (``PDGains.as_record()``)."""


SENSOR_RECORD = np.dtype([
    ("dt", np.float64),  # control period, s
    ("angle_step", np.float64),  # rad per encoder count at the joint; 0 = exact angle
    ("velocity_alpha", np.float64),  # first-order low-pass gain per tick; 1 = no filter
    ("velocity_range", np.float64),  # rad/s: the velocity reading saturates at +-range
    ("noise_kind", np.int64),  # the driver's DriverNoise: 0 uniform_relative, 1 gaussian, 2 none
    ("noise_level", np.float64),  # its level (relative, or A for gaussian)
    ("noise_floor", np.float64),  # its Gaussian floor, A
    ("current_step", np.float64),  # A per ADC count; 0 = no quantisation
    ("current_range", np.float64),  # A: the ADC's rails are +-current_range
    ("code_low", np.float64),  # lowest ADC code, -2^(bits-1)
    ("code_high", np.float64),  # highest ADC code, 2^(bits-1) - 1
    ("current_latency", np.int64),  # ticks (0 or 1) between sampling and reporting
    ("gyro_noise", np.float64),  # white noise std per sample, rad/s
    ("accel_noise", np.float64),  # white noise std per sample, m/s^2
    ("gravity", np.float64),  # m/s^2, along world -z
    ("attitude_gain", np.float64),  # complementary filter: share of the accel tilt per tick
    ("dropout_probability", np.float64),  # per joint and tick
    ("stuck_probability", np.float64),  # per joint and tick (rate * dt)
    ("stuck_ticks", np.int64),  # how long a stuck encoder holds its angle
    ("saturation_probability", np.float64),  # per joint and tick
], align=True)
"""``sensors.SensorParams`` (with the driver's ``DriverNoise``) as the compiled code reads it
(``SensorModel.record``)."""

# Rows of the joint buffer (JOINT_ROWS, ticks, legs, 2) of ``Quadruped.track``.
J_TRUE_Q, J_TRUE_DQ, J_Q, J_DQ, J_COMMANDED, J_CURRENT, J_APPLIED, J_MEASURED = range(8)
JOINT_ROWS = 8

# Bits of the per-sample fault mask (``TrackRecord.faults``).
FAULT_DROPPED = 1  # the tick's encoder + current sample of the joint was lost
FAULT_STUCK = 2  # the joint's encoder reading is frozen
FAULT_SATURATED = 4  # the current reading was driven to the ADC rail

# Rows of the per-robot sensor state arrays (``SensorModel``), each (rows, legs, 2).
ENC_RAW, ENC_VELOCITY, ENC_Q_OUT, ENC_DQ_OUT, ENC_STUCK_ANGLE, ENC_STUCK_LEFT = range(6)
ENCODER_STATE_ROWS = 6
CUR_PENDING, CUR_PENDING_RAIL, CUR_OUT, CUR_PRIMED = range(4)
CURRENT_STATE_ROWS = 4
# Entries of the IMU state: previous base velocity (world), the attitude filter's gravity
# estimate (body frame), primed flags.
IMU_VX, IMU_VY, IMU_VZ, IMU_GX, IMU_GY, IMU_GZ, IMU_V_PRIMED, IMU_ATT_PRIMED = range(8)
IMU_STATE_SIZE = 8
# Columns of the per-tick base state ``sense_imu`` reads: linear and angular velocity (world
# frame), orientation quaternion (x, y, z, w).
BASE_LINEAR, BASE_ANGULAR, BASE_QUATERNION = 0, 3, 6
BASE_COLUMNS = 10
# Rows of the IMU output (IMU_ROWS, ticks, 3) of ``sense_imu``.
IMU_GYRO, IMU_ACCEL, IMU_TRUE_GYRO, IMU_TRUE_ACCEL = range(4)
IMU_ROWS = 4
# Channels of the per-tick uniform draws (ticks, UNIFORM_CHANNELS, legs, 2).
U_RELATIVE, U_DROPOUT, U_STUCK, U_SATURATION = range(4)
UNIFORM_CHANNELS = 4
# Columns of the per-tick standard normal draws (ticks, NORMAL_COLUMNS).
N_GAUSSIAN, N_FLOOR, N_GYRO, N_ACCEL = 0, 8, 16, 19
NORMAL_COLUMNS = 22


def make_record(dtype: np.dtype, **fields: object) -> np.ndarray:
    """A 0-d, read-only record array of ``dtype`` with every field set by name."""
    if set(fields) != set(dtype.names):
        raise ValueError(f"record {dtype.names} needs exactly these fields, got {sorted(fields)}")
    record = np.zeros((), dtype)
    for name, value in fields.items():
        record[name] = value
    record.flags.writeable = False
    return record


@njit(cache=True)
def _clip(value, lower, upper):
    return np.minimum(np.maximum(value, lower), upper)


@njit(cache=True)
def pd_law(q_des, dq_des, q, dq, kp, kd, limit):
    """PD joint torque, N*m, clipped to +-``limit``."""
    return _clip(kp * (q_des - q) + kd * (dq_des - dq), -limit, limit)


@njit(cache=True)
def friction(omega, motor):
    """Joint-side friction opposing the motion at ``omega`` (rad/s), N*m: viscous plus
    tanh-smoothed Coulomb."""
    return motor.viscous_friction * omega + motor.coulomb_friction * np.tanh(
        omega / motor.coulomb_smoothing)


@njit(cache=True)
def current_bounds(omega, motor):
    """(lower, upper) achievable motor current at joint velocity ``omega`` (rad/s), A.

    The back-EMF k_e * N * omega (k_e = k_t in SI units) eats into the supply voltage, so the
    current available in the direction of motion shrinks with speed; both bounds are capped by
    the driver's limit.
    """
    back_emf = motor.torque_per_amp * omega
    limit = motor.current_limit
    upper = _clip((motor.supply_voltage - back_emf) / motor.resistance, -limit, limit)
    lower = _clip((-motor.supply_voltage - back_emf) / motor.resistance, -limit, limit)
    return lower, upper


@njit(cache=True)
def driver_current(torque, omega, motor):
    """Motor current (A) the driver delivers for a commanded joint torque (N*m) at ``omega``."""
    lower, upper = current_bounds(omega, motor)
    return _clip(torque / motor.torque_per_amp, lower, upper)


@njit(cache=True)
def delivered_torque(current, omega, motor):
    """Torque reaching the joint (what the simulator applies) for motor ``current`` (A), N*m."""
    return motor.torque_per_amp * current - friction(omega, motor)


@njit(cache=True)
def driver_reading(current, relative, additive):
    """The driver's noisy reading of ``current`` (A) for drawn noise (see ``motor.draw_noise``)."""
    return current * relative + additive


@njit(cache=True)
def actuate_tick(k, q, dq, q_des, dq_des, gains, torque_limit, motor, relative, additive,
                 commanded, current, applied, measured):
    """Tick ``k`` of a block of control ticks on all legs; block arrays (ticks, legs, 2).

    Reads row ``k`` of the encoder state ``q``, ``dq``, of the targets ``q_des``, ``dq_des``
    and of the drawn driver noise ``relative``, ``additive``, the 0-d records ``gains``
    (``GAIN_RECORD``) and ``motor`` (``MOTOR_RECORD``) and the per-joint ``torque_limit``
    (legs, 2) N*m; writes row ``k`` of ``commanded`` (PD torque, N*m), ``current`` (true, A),
    ``applied`` (N*m, what the simulator gets) and ``measured`` (A, the driver's reading).
    """
    gains, motor = gains[()], motor[()]
    for leg in range(q.shape[1]):
        for j in range(2):
            w = dq[k, leg, j]
            tau = pd_law(q_des[k, leg, j], dq_des[k, leg, j], q[k, leg, j], w, gains.kp[j],
                         gains.kd[j], torque_limit[leg, j])
            i = driver_current(tau, w, motor)
            commanded[k, leg, j] = tau
            current[k, leg, j] = i
            applied[k, leg, j] = delivered_torque(i, w, motor)
            measured[k, leg, j] = driver_reading(i, relative[k, leg, j], additive[k, leg, j])


# ------------------------------------------------------------------------------ sensors


@njit(cache=True)
def quantise(value, step):
    """``value`` rounded to the nearest multiple of ``step`` (unchanged for step 0)."""
    if step > 0.0:
        return step * np.floor(value / step + 0.5)
    return value


@njit(cache=True)
def encoder_tick(k, true_q, q, dq, uniforms, faults, state, sensor):
    """Tick ``k`` of the encoders of all joints: writes row ``k`` of the readings ``q``
    (rad) and ``dq`` (rad/s) from the true angles ``true_q`` (ticks, legs, 2).

    Per joint: the angle is quantised to the encoder's step (or frozen while the encoder is
    stuck); the velocity is its backward difference over the tick, low-passed, and reported
    saturated at +-``velocity_range``; a dropped
    sample reports the last reported pair again (the driver holds it). The driver's own
    difference and filter run on every tick, dropped or not. ``uniforms`` (ticks,
    ``UNIFORM_CHANNELS``, legs, 2) U(0, 1) draws decide the faults; ``faults`` (ticks,
    legs, 2) gets their bits; ``state`` (``ENCODER_STATE_ROWS``, legs, 2) persists.
    """
    s = sensor[()]
    for leg in range(true_q.shape[1]):
        for j in range(2):
            mask = 0
            if state[ENC_STUCK_LEFT, leg, j] > 0:
                state[ENC_STUCK_LEFT, leg, j] -= 1
                raw = state[ENC_STUCK_ANGLE, leg, j]
                mask |= FAULT_STUCK
            elif uniforms[k, U_STUCK, leg, j] < s.stuck_probability:
                state[ENC_STUCK_LEFT, leg, j] = s.stuck_ticks - 1
                raw = state[ENC_RAW, leg, j]  # frozen at the last reading
                state[ENC_STUCK_ANGLE, leg, j] = raw
                mask |= FAULT_STUCK
            else:
                raw = quantise(true_q[k, leg, j], s.angle_step)
            velocity = state[ENC_VELOCITY, leg, j]
            velocity += s.velocity_alpha * ((raw - state[ENC_RAW, leg, j]) / s.dt - velocity)
            state[ENC_RAW, leg, j] = raw
            state[ENC_VELOCITY, leg, j] = velocity
            if uniforms[k, U_DROPOUT, leg, j] < s.dropout_probability:
                mask |= FAULT_DROPPED
            else:
                state[ENC_Q_OUT, leg, j] = raw
                state[ENC_DQ_OUT, leg, j] = min(max(velocity, -s.velocity_range),
                                                s.velocity_range)
            q[k, leg, j] = state[ENC_Q_OUT, leg, j]
            dq[k, leg, j] = state[ENC_DQ_OUT, leg, j]
            faults[k, leg, j] = mask


@njit(cache=True)
def encoder_block(true_q, q, dq, uniforms, faults, state, sensor):
    """``encoder_tick`` over every tick of a block (readings without a control loop)."""
    for k in range(true_q.shape[0]):
        encoder_tick(k, true_q, q, dq, uniforms, faults, state, sensor)


@njit(cache=True)
def sensed_actuate_tick(k, joint, q_des, dq_des, uniforms, faults, state, sensor, gains,
                        torque_limit, motor):
    """Tick ``k`` of a block as a real robot runs it, on the block's joint buffer ``joint``
    (``JOINT_ROWS``, ticks, legs, 2; one array, so one argument to dispatch): from row
    ``k`` of the true state (``J_TRUE_Q``, ``J_TRUE_DQ``) ``encoder_tick`` writes the
    readings (``J_Q``, ``J_DQ``); the PD law acts on the readings; the motor chain's back-EMF
    limit and friction see the true joint velocity (physics). Writes ``J_COMMANDED`` (N*m),
    ``J_CURRENT`` (true, A) and ``J_APPLIED`` (N*m). Other arguments as in ``encoder_tick``
    and ``actuate_tick``."""
    q, dq = joint[J_Q], joint[J_DQ]
    encoder_tick(k, joint[J_TRUE_Q], q, dq, uniforms, faults, state, sensor)
    gains, motor = gains[()], motor[()]
    for leg in range(q.shape[1]):
        for j in range(2):
            w = joint[J_TRUE_DQ, k, leg, j]
            tau = pd_law(q_des[k, leg, j], dq_des[k, leg, j], q[k, leg, j], dq[k, leg, j],
                         gains.kp[j], gains.kd[j], torque_limit[leg, j])
            i = driver_current(tau, w, motor)
            joint[J_COMMANDED, k, leg, j] = tau
            joint[J_CURRENT, k, leg, j] = i
            joint[J_APPLIED, k, leg, j] = delivered_torque(i, w, motor)


@njit(cache=True)
def adc_reading(value, sensor):
    """(reading A, at a rail) of the current ADC for an input of ``value`` A."""
    s = sensor
    if s.current_step > 0.0:
        code = min(max(np.floor(value / s.current_step + 0.5), s.code_low), s.code_high)
        return code * s.current_step, code == s.code_low or code == s.code_high
    clipped = min(max(value, -s.current_range), s.current_range)
    return clipped, abs(value) >= s.current_range


@njit(cache=True)
def sense_currents(current, uniforms, normals, offset, faults, state, sensor, measured,
                   valid):
    """The driver's current readings of a block: ``measured`` (ticks, legs, 2) A and
    ``valid`` (same shape, bool) from the true ``current``.

    Per joint and tick: the driver's noise (its ``DriverNoise``, from ``uniforms`` channel
    ``U_RELATIVE`` and ``normals``), plus the per-episode ``offset`` (legs, 2) A; a
    saturation fault drives the sample to the rail of its sign; the ADC quantises and clips
    it; with latency 1 the sample is reported one tick late (the first tick repeats its own);
    a dropped sample (``FAULT_DROPPED`` in ``faults``, set by the encoder) reports the last
    reported reading again. ``valid`` is False for a dropped sample and for a reading at a
    rail. ``state`` (``CURRENT_STATE_ROWS``, legs, 2) persists across blocks.
    """
    s = sensor[()]
    for k in range(current.shape[0]):
        for leg in range(current.shape[1]):
            for j in range(2):
                column = 2 * leg + j
                i = current[k, leg, j]
                if s.noise_kind == 0:
                    value = i * (1.0 + s.noise_level * (2.0 * uniforms[k, U_RELATIVE, leg, j]
                                                        - 1.0))
                elif s.noise_kind == 1:
                    value = i + s.noise_level * normals[k, N_GAUSSIAN + column]
                else:
                    value = i
                value += s.noise_floor * normals[k, N_FLOOR + column] + offset[leg, j]
                if uniforms[k, U_SATURATION, leg, j] < s.saturation_probability:
                    value = s.current_range if value >= 0.0 else -s.current_range
                    faults[k, leg, j] |= FAULT_SATURATED
                reading, rail = adc_reading(value, s)
                if s.current_latency > 0:  # report the previous tick's sample, keep this one
                    if state[CUR_PRIMED, leg, j] == 0.0:
                        state[CUR_PENDING, leg, j] = reading
                        state[CUR_PENDING_RAIL, leg, j] = 1.0 if rail else 0.0
                    late, late_rail = state[CUR_PENDING, leg, j], state[CUR_PENDING_RAIL, leg, j]
                    state[CUR_PENDING, leg, j] = reading
                    state[CUR_PENDING_RAIL, leg, j] = 1.0 if rail else 0.0
                    reading, rail = late, late_rail != 0.0
                if faults[k, leg, j] & FAULT_DROPPED and state[CUR_PRIMED, leg, j] != 0.0:
                    measured[k, leg, j] = state[CUR_OUT, leg, j]
                    valid[k, leg, j] = False
                else:
                    state[CUR_OUT, leg, j] = reading
                    measured[k, leg, j] = reading
                    valid[k, leg, j] = not (rail or faults[k, leg, j] & FAULT_DROPPED)
                state[CUR_PRIMED, leg, j] = 1.0


@njit(cache=True)
def rotation_from_quaternion(x, y, z, w):
    """Body-to-world rotation matrix (3, 3) of the unit quaternion (x, y, z, w)."""
    r = np.empty((3, 3))
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - z * w)
    r[0, 2] = 2.0 * (x * z + y * w)
    r[1, 0] = 2.0 * (x * y + z * w)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - x * w)
    r[2, 0] = 2.0 * (x * z - y * w)
    r[2, 1] = 2.0 * (y * z + x * w)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


@njit(cache=True)
def tilt_from_specific_force(fx, fy, fz):
    """(roll, pitch) rad of a body at rest whose accelerometer reads (fx, fy, fz) m/s^2
    (roll-pitch-yaw convention R = Rz Ry Rx, as PyBullet's Euler angles)."""
    return np.arctan2(fy, fz), np.arctan2(-fx, np.sqrt(fy * fy + fz * fz))


@njit(cache=True)
def attitude_update(state, p, q, r, fx, fy, fz, sensor):
    """One complementary-filter step on the gravity direction in the body frame
    (``state[IMU_GX:IMU_GZ + 1]``, the specific force a resting body would read): rotate it
    with the body over the tick, d/dt v = -omega x v with the gyro rates (p, q, r) rad/s,
    then move ``attitude_gain`` of the way towards the accelerometer's reading (fx, fy, fz).
    The correction is linear in the reading, so the body's accelerations average out over
    the filter's time constant instead of biasing the tilt (as averaging per-tick tilt
    angles would). Returns the (roll, pitch) of the estimate, rad."""
    s = sensor
    gx, gy, gz = state[IMU_GX], state[IMU_GY], state[IMU_GZ]
    gx, gy, gz = (gx - (q * gz - r * gy) * s.dt, gy - (r * gx - p * gz) * s.dt,
                  gz - (p * gy - q * gx) * s.dt)
    gx += s.attitude_gain * (fx - gx)
    gy += s.attitude_gain * (fy - gy)
    gz += s.attitude_gain * (fz - gz)
    state[IMU_GX], state[IMU_GY], state[IMU_GZ] = gx, gy, gz
    return tilt_from_specific_force(gx, gy, gz)


@njit(cache=True)
def sense_imu(base, normals, bias, state, sensor, ideal, imu, attitude):
    """The base IMU over a block, read at each tick's start (before the physics step).

    Input per tick from PyBullet, ``base`` (ticks, ``BASE_COLUMNS``): the base's linear
    (m/s) and angular (rad/s) velocity, world frame, and its orientation quaternion
    (x, y, z, w) (columns ``BASE_LINEAR``, ``BASE_ANGULAR``, ``BASE_QUATERNION``). Writes ``imu``
    (``IMU_ROWS``, ticks, 3): the gyro and accelerometer readings and the exact body-frame
    rate (rad/s) and specific force R^T (a - g) (m/s^2; a resting body reads (0, 0, +g)),
    a the base acceleration over the previous step from the velocity difference; and
    ``attitude`` (2, ticks, 2): the attitude filter's (roll, pitch) and the true one, rad.
    The readings add ``bias`` (6,) (gyro, accel) and white noise (``normals`` columns
    ``N_GYRO``, ``N_ACCEL`` times the sensor's std); the filter (``attitude_update``) starts
    at the first reading's tilt. With ``ideal`` the readings are the exact values. ``state``
    (``IMU_STATE_SIZE``,) persists across blocks.
    """
    s = sensor[()]
    a = np.empty(3)
    for k in range(base.shape[0]):
        rot = rotation_from_quaternion(base[k, BASE_QUATERNION], base[k, BASE_QUATERNION + 1],
                                       base[k, BASE_QUATERNION + 2],
                                       base[k, BASE_QUATERNION + 3])
        if state[IMU_V_PRIMED] == 0.0:
            for c in range(3):
                state[IMU_VX + c] = base[k, BASE_LINEAR + c]
            state[IMU_V_PRIMED] = 1.0
        for c in range(3):
            a[c] = (base[k, BASE_LINEAR + c] - state[IMU_VX + c]) / s.dt
            state[IMU_VX + c] = base[k, BASE_LINEAR + c]
        a[2] += s.gravity
        for c in range(3):
            w_body = 0.0
            f_body = 0.0
            for m in range(3):
                w_body += rot[m, c] * base[k, BASE_ANGULAR + m]
                f_body += rot[m, c] * a[m]
            imu[IMU_TRUE_GYRO, k, c] = w_body
            imu[IMU_TRUE_ACCEL, k, c] = f_body
            if ideal:
                imu[IMU_GYRO, k, c] = w_body
                imu[IMU_ACCEL, k, c] = f_body
            else:
                imu[IMU_GYRO, k, c] = w_body + bias[c] + s.gyro_noise * normals[k, N_GYRO + c]
                imu[IMU_ACCEL, k, c] = (f_body + bias[3 + c]
                                        + s.accel_noise * normals[k, N_ACCEL + c])
        true_roll = np.arctan2(rot[2, 1], rot[2, 2])
        true_pitch = np.arcsin(min(max(-rot[2, 0], -1.0), 1.0))
        attitude[1, k, 0], attitude[1, k, 1] = true_roll, true_pitch
        if ideal:
            attitude[0, k, 0], attitude[0, k, 1] = true_roll, true_pitch
            continue
        gx, gy, gz = imu[IMU_GYRO, k, 0], imu[IMU_GYRO, k, 1], imu[IMU_GYRO, k, 2]
        fx, fy, fz = imu[IMU_ACCEL, k, 0], imu[IMU_ACCEL, k, 1], imu[IMU_ACCEL, k, 2]
        if state[IMU_ATT_PRIMED] == 0.0:  # start at the first reading's tilt
            state[IMU_GX], state[IMU_GY], state[IMU_GZ] = fx, fy, fz
            state[IMU_ATT_PRIMED] = 1.0
            roll, pitch = tilt_from_specific_force(fx, fy, fz)
        else:
            roll, pitch = attitude_update(state, gx, gy, gz, fx, fy, fz, s)
        attitude[0, k, 0], attitude[0, k, 1] = roll, pitch


@njit(cache=True)
def sense_block(current, uniforms, normals, offset, faults, current_state, base, bias,
                imu_state, sensor, measured, valid, imu, attitude):
    """``sense_currents`` then ``sense_imu`` (not ideal) on a block: one compiled call
    after the control loop of ``Quadruped.track``."""
    sense_currents(current, uniforms, normals, offset, faults, current_state, sensor,
                   measured, valid)
    sense_imu(base, normals, bias, imu_state, sensor, False, imu, attitude)
