"""The generalized-momentum observer of each 2-DoF leg on a moving base: the field's
model-based, sensor-free contact baseline (``momentum-observer``).

References: A. De Luca and R. Mattone, "Sensorless robot collision detection and hybrid
force/motion control", ICRA 2005 (and "Actuator failure detection and isolation using
generalized momenta", ICRA 2003); G. Bledt, P. M. Wensing, S. Ingersoll and S. Kim,
"Contact Model Fusion for Event-Based Locomotion in Unstructured Terrains", ICRA 2018
(MIT Cheetah 3's per-leg momentum observer).

The model
---------
Per leg, q = (hip, knee) relative to the body (``estimator.kinematics``: leg plane x
forward, z up, theta = 0 points a link straight down, positive angles swing it backwards
about +y). The body pitches at omega_y (the gyro's y) and its hip point accelerates. In a
frame that translates with the hip and keeps the body's orientation, the leg is a planar
2-link arm under the effective gravity g_eff = -f_hip, minus the hip's specific force
(``estimator.body``: +9.81 z at rest, so g_eff = (0, -9.81)), and its links turn at the
absolute rates omega_y + dq_hip and omega_y + dq_hip + dq_knee. With v = dq + omega_y e,
e = (1, 0), and ``LegInertia``'s m1, c1, I1 (thigh), m2, c2, I2 (shank), m3, I3 (foot at
the shank's end, l2), l1, l2 the link lengths:

    a = m1 c1^2 + I1 + (m2 + m3) l1^2,   b = m2 c2^2 + I2 + m3 l2^2 + I3,
    d = (m2 c2 + m3 l2) l1
    M(q_knee) = [[a + b + 2 d cos q_k, b + d cos q_k], [b + d cos q_k, b]]
    T = 1/2 v^T M v,   p = dT/d(dq) = M v              (generalized momentum)
    dT/dq = (0, -d sin q_k v_1 (v_1 + v_2))
    V(q, t) = -sum_i m_i g_eff(t) . r_i(q)
            = A (g_x sin q_h + g_z cos q_h) + B (g_x sin(q_h + q_k) + g_z cos(q_h + q_k)),
    A = m1 c1 + (m2 + m3) l1,  B = m2 c2 + m3 l2

Lagrange's equations with the base motion as a given function of time:

    dp/dt = tau_m - friction(dq) + dT/dq - dV/dq + tau_ext,   tau_ext = J(q)^T F_ext

where tau_m = torque_per_amp * current is the driver's torque and friction the joint-side
law of the motor's datasheet (viscous + tanh-smoothed Coulomb, ``LegInertia``).

The observer (De Luca's residual), discretized on the control tick dt:

    beta_k = tau_k - friction_k + dT/dq_k - dV/dq_k
    I_k = I_{k-1} + dt (beta_{k-1} + r_{k-1}),   r_k = K (p_k - p_0 - I_k)

i.e. r_k = (1 - K dt) r_{k-1} + K (p_k - p_{k-1} - dt beta_{k-1}): a first-order low-pass
of gain K (1/s) on tau_ext. The tick's beta enters the next tick's update because the
torque read at tick k is the one that acts until tick k + 1's reading (the simulator's and
a real driver's zero-order hold; beta_k in its place would add K dt (beta_k - beta_{k-1}) to
the residual, the torque's change over a tick times K dt = 0.4 at 500 Hz and K = 200 1/s).
No joint acceleration is needed, and no body
angular acceleration either: the pitch acceleration enters through p (via omega_y), not as
a differenced-gyro term.

The hip's specific force. ``estimator.body``'s f_hip = f + alpha x r + omega x (omega x r)
carries alpha x r, the hip's tangential acceleration from the body's angular acceleration
(the gyro differenced over 4 ms). That term is physical (the hip point does accelerate),
so ``hip_alpha=True`` (the default) keeps it; ``hip_alpha=False`` drops it (the IMU's f and
the centripetal term only). Measured on the calibration's walking free swings (training
seeds, zero and random actions, ``estimator_lab.momentum_calibration --compare``): with the
term the 0.99 quantile of |r| is 1.24 / 0.53 N*m (hip / knee) at 500 Hz and K = 200 1/s,
without it 2.66 / 1.08 N*m, and the contact F1 0.974 against 0.960 (1 kHz, K = 300 1/s: 0.980
against 0.956). The differenced gyro's noise and 2 ms lag cost less than the missing
tangential acceleration of a hip 0.22 m from the IMU.

Contact. The residual's dead band over the calibrated per-joint threshold T_thr gives the
foot force F = J^-T sign(r) max(0, |r| - T_thr) (``estimator.impact.foot_force`` of the
motors' surplus -r: a contact's external torque r is what the motors would have to cancel),
and ``detected`` = any joint's |r| > T_thr. The threshold is a high quantile of |r| on
walking free-swing ticks (``estimator_lab.momentum_calibration``), shipped per control rate
as ``models/momentum_observer.calibration.<rate>hz.json``.

Gain. K trades the residual's noise (the momentum's noise times K: encoder steps, the
velocity filter's lag, the model's errors) against its memory: after liftoff the stance's
external torque (several N*m) decays as exp(-K t) inside the swing, and that tail sets the
free-swing threshold at low K. The calibration measures the contact F1 at K = 50..400 1/s
and ships the best: 200 1/s at 500 Hz (F1 0.974, against 0.961 at 100 and 0.944 at 400), 300
1/s at 1 kHz (0.980).

Missing samples (NaN q, dq or current) are held at the last good reading, as the driver
does; outputs are always finite. The planar model ignores roll and yaw (out-of-plane)
motion of the body.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from estimator import tick
from estimator.body import alpha_window
from estimator.impact import foot_force_std
from estimator.kinematics import LegGeometry
from estimator.pipeline import nearest_shipped
from estimator.pipeline import shipped_rates as pipeline_shipped_rates
from estimator.protocol import ContactEstimate, RobotDescription, SensorBlock
from estimator.tick import foot_force

tick.refresh_cache_of(__file__)

CALIBRATION_PREFIX = "momentum_observer.calibration."
DEFAULT_GAIN = 100.0  # 1/s (the calibration files hold the study it was chosen by)


@dataclass(frozen=True)
class LegInertia:
    """Rigid-body parameters of one leg and its actuators' "datasheet" (defaults: the URDF's
    ``assets/urdf/quadruped.urdf`` and ``quadenv.motor.MotorParams()``; a test holds them
    equal).

    Attributes:
        thigh_mass, shank_mass, foot_mass: kg.
        thigh_com, shank_com: distance of the link's centre of mass from its joint, m.
        thigh_inertia, shank_inertia, foot_inertia: about the centre of mass's y axis,
            kg*m^2 (the foot is a sphere at the shank's end, ``link2`` from the knee).
        torque_per_amp: joint torque per motor ampere, k_t * N, N*m/A.
        viscous_friction: N*m*s/rad; coulomb_friction: N*m; coulomb_smoothing: rad/s
            (friction = viscous * w + coulomb * tanh(w / smoothing), joint side).
    """

    thigh_mass: float = 0.45
    thigh_com: float = 0.125
    thigh_inertia: float = 0.00240375
    shank_mass: float = 0.25
    shank_com: float = 0.125
    shank_inertia: float = 0.00132083
    foot_mass: float = 0.05
    foot_inertia: float = 8e-06
    torque_per_amp: float = 0.72
    viscous_friction: float = 0.02
    coulomb_friction: float = 0.08
    coulomb_smoothing: float = 0.05

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"LegInertia.{name} must be finite and >= 0, got {value}")
        if not (self.torque_per_amp > 0 and self.coulomb_smoothing > 0):
            raise ValueError("LegInertia.torque_per_amp and coulomb_smoothing must be > 0")

    def constants(self, geometry: LegGeometry = LegGeometry()) -> tuple[float, ...]:
        """(a, b, d, A, B) of the module docstring for links of ``geometry``."""
        l1, l2 = geometry.link1, geometry.link2
        m1, m2, m3 = self.thigh_mass, self.shank_mass, self.foot_mass
        a = m1 * self.thigh_com**2 + self.thigh_inertia + (m2 + m3) * l1**2
        b = m2 * self.shank_com**2 + self.shank_inertia + m3 * l2**2 + self.foot_inertia
        d = (m2 * self.shank_com + m3 * l2) * l1
        return a, b, d, m1 * self.thigh_com + (m2 + m3) * l1, m2 * self.shank_com + m3 * l2

    def friction(self, dq: np.ndarray) -> np.ndarray:
        """Joint-side friction opposing ``dq`` (rad/s), N*m."""
        return self.viscous_friction * dq + self.coulomb_friction * np.tanh(
            dq / self.coulomb_smoothing)


def mass_matrix(q: np.ndarray, inertia: LegInertia = LegInertia(),
                geometry: LegGeometry = LegGeometry()) -> np.ndarray:
    """M(q) of the absolute-rate velocity v = dq + omega_y e, (..., 2, 2) kg*m^2."""
    a, b, d, _, _ = inertia.constants(geometry)
    c = np.cos(np.asarray(q, dtype=float)[..., 1])
    out = np.empty(c.shape + (2, 2))
    out[..., 0, 0] = a + b + 2.0 * d * c
    out[..., 0, 1] = out[..., 1, 0] = b + d * c
    out[..., 1, 1] = b
    return out


def leg_terms(q: np.ndarray, v: np.ndarray, g_eff: np.ndarray, inertia: LegInertia,
              geometry: LegGeometry, constants: tuple[float, ...] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(p = M v, dT/dq - dV/dq), both (..., 2), for joint angles q (..., 2) rad, absolute
    rates v (..., 2) rad/s and the effective gravity g_eff (..., 2) = (x, z) m/s^2."""
    a, b, d, big_a, big_b = constants or inertia.constants(geometry)
    qh, qk = q[..., 0], q[..., 1]
    v1, v2 = v[..., 0], v[..., 1]
    ck, sk = np.cos(qk), np.sin(qk)
    m12 = b + d * ck
    p = np.empty(q.shape)
    p[..., 0] = (a + b + 2.0 * d * ck) * v1 + m12 * v2
    p[..., 1] = m12 * v1 + b * v2
    gx, gz = g_eff[..., 0], g_eff[..., 1]
    c1, s1 = np.cos(qh), np.sin(qh)
    c12, s12 = np.cos(qh + qk), np.sin(qh + qk)
    dv_knee = big_b * (gx * c12 - gz * s12)
    force = np.empty(q.shape)
    force[..., 0] = -(big_a * (gx * c1 - gz * s1) + dv_knee)
    force[..., 1] = -d * sk * v1 * (v1 + v2) - dv_knee
    return p, force


def hip_specific_force(gyro: np.ndarray, accel: np.ndarray, alpha: np.ndarray | None,
                       hip_offsets: np.ndarray) -> np.ndarray:
    """The hip's specific force in the leg plane, (T, legs, 2) = (x, z) m/s^2:
    f + alpha x r + omega x (omega x r) (``alpha`` None: without the alpha x r term)."""
    w = gyro[:, None, :]
    r = hip_offsets[None, :, :]
    f = accel[:, None, :] + np.cross(w, np.cross(w, r))
    if alpha is not None:
        f = f + np.cross(alpha[:, None, :], r)
    return f[..., [0, 2]]


@dataclass(frozen=True)
class MomentumResult:
    """The observer's own output over a block (``ContactEstimate.detail``).

    Attributes:
        residual: r, the estimate of the external joint torque, (T, 4, 2) N*m.
        threshold: the per-joint dead band (hip, knee), (2,) N*m.
    """

    residual: np.ndarray
    threshold: np.ndarray

    @classmethod
    def concatenate(cls, results: list[MomentumResult]) -> MomentumResult:
        return cls(np.concatenate([r.residual for r in results]), results[-1].threshold)


def shipped_rates() -> list[float]:
    """Control rates (Hz) with a shipped calibration, ascending."""
    return pipeline_shipped_rates(CALIBRATION_PREFIX)


def calibration_path(control_hz: float) -> Path:
    """The shipped calibration at ``control_hz``, or the nearest rate's with a
    ``CalibrationRateWarning``."""
    return nearest_shipped(CALIBRATION_PREFIX, control_hz, "momentum-observer calibration",
                           f"python -m estimator_lab.momentum_calibration --control-hz "
                           f"{control_hz:g} writes one")


def load_calibration(path: str | Path) -> dict[str, Any]:
    """A calibration file's content (``threshold`` (2,) N*m, ``gain`` 1/s, ...)."""
    data = json.loads(Path(path).read_text())
    threshold = np.asarray(data["threshold"], dtype=float)
    if threshold.shape != (2,) or not np.all(np.isfinite(threshold) & (threshold >= 0)):
        raise ValueError(f"{path}: threshold must be 2 finite values >= 0 N*m, got "
                         f"{data['threshold']!r}")
    return data


class MomentumObserver:
    """De Luca's generalized-momentum observer per leg on the moving base (module
    docstring): one compiled loop over the block's ticks and the 4 legs (~20 us a block of
    12 ticks).

    Args:
        control_hz: control rate, Hz.
        gain: K, 1/s (None: the calibration's gain, which its threshold was set for).
        calibration: a calibration file (None: the shipped one of the rate).
        threshold: per-joint dead band (hip, knee) N*m instead of the calibration's.
        hip_alpha: include alpha x r (the differenced gyro) in the hip's specific force.
        inertia: the leg's rigid-body and friction constants.
        with_std: also return ``force_std``, the detection floor: the foot force whose joint
            torques equal the dead band at the tick's q (as ``ann-ukf``'s, with this
            observer's constant threshold; ~70 us a block).

    ``detail`` of each estimate is a ``MomentumResult``.
    """

    name = "momentum-observer"

    def __init__(
        self,
        *,
        control_hz: float,
        gain: float | None = None,
        calibration: str | Path | None = None,
        threshold: tuple[float, float] | np.ndarray | None = None,
        hip_alpha: bool = True,
        inertia: LegInertia = LegInertia(),
        with_std: bool = False,
    ) -> None:
        self.has_std = bool(with_std)
        self.dt = 1.0 / float(control_hz)
        data: dict[str, Any] = {}
        if threshold is None or gain is None:
            data = load_calibration(calibration_path(control_hz) if calibration is None
                                    else calibration)
        self.gain = float(data.get("gain", DEFAULT_GAIN) if gain is None else gain)
        if not (self.gain > 0 and self.gain * self.dt < 1.0):
            raise ValueError(f"gain must be in (0, 1/dt) = (0, {1 / self.dt:g}) 1/s, "
                             f"got {self.gain}")
        self.threshold = np.asarray(data["threshold"] if threshold is None else threshold,
                                    dtype=float).reshape(2)
        if gain is not None and threshold is None and "gain" in data and \
                not np.isclose(float(data["gain"]), self.gain):
            warnings.warn(f"momentum-observer: gain {self.gain:g} 1/s with a threshold "
                          f"calibrated at {data['gain']:g} 1/s", stacklevel=2)
        self.hip_alpha = bool(hip_alpha)
        self.inertia = inertia
        self.geometry = LegGeometry()

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        self.geometry = LegGeometry(robot.link1, robot.link2)
        self._constants = np.array([*self.inertia.constants(self.geometry),
                                    self.geometry.link1, self.geometry.link2])
        i = self.inertia
        self._params = np.array([i.torque_per_amp, i.viscous_friction, i.coulomb_friction,
                                 i.coulomb_smoothing, self.dt, self.gain, *self.threshold,
                                 float(self.hip_alpha), 1.0])
        self._hips = np.ascontiguousarray(robot.hip_offsets, dtype=float)
        # state: held q, dq, current; p, beta of the last tick; r (each (4, 2))
        self._state = np.zeros((6, 4, 2))
        self._imu = np.zeros((2, 3))  # held gyro, accel
        self._history = np.zeros((alpha_window(self.dt), 3))  # gyro, oldest first
        self._run(first)  # p_0 and beta_0: the residual starts at 0 (first flag in params)

    def _run(self, block: SensorBlock) -> tuple[np.ndarray, ...]:
        n = block.n_ticks
        out = (np.empty((n, 4, 2)), np.empty((n, 4, 2)), np.empty((n, 4)),
               np.empty((n, 4), dtype=np.bool_), np.empty((n, 4, 2)))
        _observe(*(np.ascontiguousarray(x, dtype=float) for x in
                   (block.q, block.dq, block.current, block.gyro, block.accel)),
                 self._hips, self._constants, self._params, self._state, self._imu,
                 self._history, *out)
        return out

    def run(self, block: SensorBlock) -> ContactEstimate:
        residual, force, magnitude, detected, q_held = self._run(block)
        std = None
        if self.has_std:
            std = foot_force_std(q_held, np.diag(np.square(self.threshold)), self.geometry)
        return ContactEstimate(force, magnitude, detected, std,
                               MomentumResult(residual, self.threshold.copy()))


@njit(cache=True)
def _observe(q, dq, current, gyro, accel, hips, constants, params, state, imu, history,
             out_r, out_force, out_magnitude, out_detected, out_q):
    """The observer over a block's ticks (module docstring), legs and joints in a loop:
    missing readings held (``state[0:3]``, ``imu``), the gyro's last ``len(history)``
    readings for alpha, p and beta of the last tick and r in ``state[3:6]``; params[9] = 1
    marks the first tick (p_0, beta_0 taken, r = 0), then set to 0."""
    a, b, d, big_a, big_b, link1, link2 = constants
    tpa, viscous, coulomb, smoothing, dt, gain, thr_h, thr_k, with_alpha = params[:9]
    decay = 1.0 - gain * dt
    window = history.shape[0]
    threshold = (thr_h, thr_k)
    for k in range(q.shape[0]):
        for axis in range(3):
            if math.isfinite(gyro[k, axis]):
                imu[0, axis] = gyro[k, axis]
            if math.isfinite(accel[k, axis]):
                imu[1, axis] = accel[k, axis]
        wx, wy, wz = imu[0, 0], imu[0, 1], imu[0, 2]
        if params[9] > 0.0:  # the first tick: the history repeats it
            for n in range(window):
                history[n, :] = imu[0, :]
        ax = ay = az = 0.0
        if with_alpha > 0.0:
            ax = (wx - history[0, 0]) / (window * dt)
            ay = (wy - history[0, 1]) / (window * dt)
            az = (wz - history[0, 2]) / (window * dt)
        for n in range(window - 1):
            history[n, :] = history[n + 1, :]
        history[window - 1, :] = imu[0, :]
        for leg in range(q.shape[1]):
            for j in range(2):
                for field, source in ((0, q), (1, dq), (2, current)):
                    if math.isfinite(source[k, leg, j]):
                        state[field, leg, j] = source[k, leg, j]
            rx, ry, rz = hips[leg, 0], hips[leg, 1], hips[leg, 2]
            cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            gx = -(imu[1, 0] + wy * cz - wz * cy + ay * rz - az * ry)
            gz = -(imu[1, 2] + wx * cy - wy * cx + ax * ry - ay * rx)
            qh, qk = state[0, leg, 0], state[0, leg, 1]
            out_q[k, leg, 0], out_q[k, leg, 1] = qh, qk
            v1, v2 = state[1, leg, 0] + wy, state[1, leg, 1]
            ck, sk = math.cos(qk), math.sin(qk)
            m12 = b + d * ck
            p_h = (a + b + 2.0 * d * ck) * v1 + m12 * v2
            p_k = m12 * v1 + b * v2
            c1, s1 = math.cos(qh), math.sin(qh)
            c12, s12 = math.cos(qh + qk), math.sin(qh + qk)
            dv_knee = big_b * (gx * c12 - gz * s12)
            force = (-(big_a * (gx * c1 - gz * s1) + dv_knee),
                     -d * sk * v1 * (v1 + v2) - dv_knee)
            excess = [0.0, 0.0]
            detected = False
            for j in range(2):
                w = state[1, leg, j]
                beta = (tpa * state[2, leg, j] - viscous * w
                        - coulomb * math.tanh(w / smoothing) + force[j])
                p = p_h if j == 0 else p_k
                if params[9] > 0.0:
                    r = 0.0
                else:
                    r = decay * state[5, leg, j] + gain * (p - state[3, leg, j]
                                                           - dt * state[4, leg, j])
                state[3, leg, j], state[4, leg, j], state[5, leg, j] = p, beta, r
                out_r[k, leg, j] = r
                gap = abs(r) - threshold[j]
                if gap > 0.0:
                    detected = True
                    excess[j] = -gap if r > 0.0 else gap  # the motors' surplus: -r
            fx, fz = foot_force(qh, qk, excess[0], excess[1], link1, link2, 1e-3)
            if not (math.isfinite(fx) and math.isfinite(fz)):
                fx = fz = 0.0
            out_force[k, leg, 0], out_force[k, leg, 1] = fx, fz
            out_magnitude[k, leg] = math.sqrt(fx * fx + fz * fz)
            out_detected[k, leg] = detected
        params[9] = 0.0
