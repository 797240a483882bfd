"""One leg, one control tick: the estimator's specification, written once.

Every path that runs the estimator (``ImpactEstimator`` on either backend, the vectorised
functions of ``estimator.impact`` and ``estimator.ukf.KalmanTorqueFilter``) calls the compiled
scalar functions below; nothing else computes the filter update, the impact mapping or the
swing latch.

Records (numpy structured dtypes; numba reads their fields by name):

* ``TICK_PARAMS``: one estimator's constants (a 1-element array, see ``tick_params``);
* ``LEG_STATE``: one leg's filter and lifecycle state, an array of shape (n_legs,).

Units: rad, rad/s, N*m, m, N, s. Per-joint pairs are (hip, knee).

numba caches compiled code per source file and does not notice an edit to a function called
from another file: ``refresh_cache_of`` (called by each module that compiles these functions
into its own kernels) marks such a module stale when this file is newer.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit


def refresh_cache_of(module_file: str) -> None:
    """Touch ``module_file`` if this file is newer, so numba recompiles its cached kernels
    (which embed this module's functions) instead of loading stale ones. A read-only
    install is left alone (its cache is rebuilt per user by numba anyway)."""
    try:
        if os.stat(module_file).st_mtime_ns < Path(__file__).stat().st_mtime_ns:
            os.utime(module_file)
    except OSError:
        pass


JOINTS = ("hip", "knee")

JOINT_PARAMS = np.dtype(
    [
        ("process_var", "f8"),  # N_p diagonal entry, (N*m)^2
        ("measurement_var", "f8"),  # N_m diagonal entry, (N*m)^2
        ("threshold", "f8"),  # T_thr of eq. 9 at rest (the state-dependent rule's base), N*m
    ],
    align=True,
)

TICK_PARAMS = np.dtype(
    [
        ("dt", "f8"),  # control period, s (the joint acceleration is a difference over it)
        ("measurement_scale", "f8"),  # N*m per unit of the driver's reading (per A, or 1)
        ("link1", "f8"),  # m, hip axis to knee axis (the hip's lever arm)
        ("link2", "f8"),  # m, knee axis to foot centre (the knee's lever arm)
        ("min_abs_det", "f8"),  # m^2: below it |det J| the foot force is not observable
        ("max_abs_angle", "f8"),  # rad: larger encoder angles are the wrong unit
        ("max_abs_velocity", "f8"),  # rad/s: larger joint rates are the wrong unit
        ("hip", JOINT_PARAMS),
        ("knee", JOINT_PARAMS),
        ("accel_window", "i8"),  # ticks the joint acceleration is differenced over (1..4)
        ("uses_acceleration", "?"),  # the torque model takes (q, dq, ddq), not (q, dq)
        ("swing_mode", "?"),  # the paper's lifecycle: stop and hold at the first detection
    ],
    align=True,
)

JOINT_STATE = np.dtype(
    [
        ("filtered", "f8"),  # T_f, the filter's state, N*m
        ("variance", "f8"),  # C_p (diagonal entry), (N*m)^2
        ("prev_predicted", "f8"),  # T_p of the previous tick, N*m
        ("prev_q", "f8"),  # last good angle, rad
        ("prev_dq", "f8"),  # last good rate, rad/s
        ("dq_lag2", "f8"),  # the good rates before it, rad/s (for ``accel_window`` > 1)
        ("dq_lag3", "f8"),
        ("dq_lag4", "f8"),
        ("prev_threshold", "f8"),  # T_thr of the last good tick, N*m
        # Swing mode: the detecting tick's outputs, reported while latched.
        ("held_intensity", "f8"),  # N
        ("held_predicted", "f8"),  # N*m
        ("held_filtered", "f8"),  # N*m
        ("held_measured", "f8"),  # N*m (NaN where missing)
        ("held_variance", "f8"),  # (N*m)^2
        ("held_threshold", "f8"),  # N*m
    ],
    align=True,
)

# Per-joint values are sub-records (``leg.hip.filtered``), not (2,) array fields: numba makes
# an array view of such a field with reference counting, ~50x slower in a branch.
LEG_STATE = np.dtype(
    [
        ("hip", JOINT_STATE),
        ("knee", JOINT_STATE),
        ("held_force_x", "f8"),  # N, swing mode: the detecting tick's foot force
        ("held_force_z", "f8"),
        ("ticks_since_good", "f8"),  # ticks from the last good encoder sample to this one
        ("active", "?"),  # reset at least once (a leg never reset reports no impact)
        ("latched", "?"),  # swing mode: stopped at a detection until the next reset
    ],
    align=True,
)


class TickOutputs(NamedTuple):
    """One tick's outputs for n legs, in ``ImpactResult``'s field order (see its docstring)."""

    force: np.ndarray  # (n, 2) N
    force_magnitude: np.ndarray  # (n,) N
    intensity: np.ndarray  # (n, 2) N
    detected: np.ndarray  # (n,) bool
    predicted_torque: np.ndarray  # (n, 2) N*m
    filtered_torque: np.ndarray  # (n, 2) N*m
    measured_torque: np.ndarray  # (n, 2) N*m
    covariance: np.ndarray  # (n, 2, 2) (N*m)^2
    measurement_used: np.ndarray  # (n,) bool
    active: np.ndarray  # (n,) bool
    threshold: np.ndarray  # (n, 2) N*m


def tick_params(
    dt: float, measurement_scale: float, link1: float, link2: float, min_abs_det: float,
    max_abs_angle: float, max_abs_velocity: float, process_var, measurement_var, threshold,
    uses_acceleration: bool, swing_mode: bool, accel_window: int = 1,
) -> np.ndarray:
    """A ``TICK_PARAMS`` record as a 1-element array (the form the kernels take).

    ``process_var``, ``measurement_var``, ``threshold``: (hip, knee) pairs; units as in
    ``TICK_PARAMS``.
    """
    params = np.zeros(1, TICK_PARAMS)
    for name in ("dt", "measurement_scale", "link1", "link2", "min_abs_det", "max_abs_angle",
                 "max_abs_velocity", "uses_acceleration", "swing_mode", "accel_window"):
        params[name] = locals()[name]
    for j, joint in enumerate(JOINTS):
        params[joint]["process_var"] = process_var[j]
        params[joint]["measurement_var"] = measurement_var[j]
        params[joint]["threshold"] = threshold[j]
    return params


def new_leg_states(n_legs: int) -> np.ndarray:
    """``LEG_STATE`` for n legs, none started (``active`` False)."""
    return np.zeros(n_legs, LEG_STATE)


def start_legs(legs: np.ndarray, params: np.ndarray, restart: np.ndarray,
               predicted: np.ndarray, q: np.ndarray, dq: np.ndarray) -> None:
    """(Re)start the legs where ``restart`` (n,) is True, in place: T_f = T_p (n, 2) N*m at
    the start state q (n, 2) rad, dq (n, 2) rad/s, and C_p = N_p (the paper's start point).
    A latched leg runs again."""
    for j, joint in enumerate(JOINTS):
        state = legs[joint]
        state["filtered"][restart] = predicted[restart, j]
        state["variance"][restart] = params[joint]["process_var"][0]
        state["prev_predicted"][restart] = predicted[restart, j]
        state["prev_q"][restart] = q[restart, j]
        for name in ("prev_dq", "dq_lag2", "dq_lag3", "dq_lag4"):
            state[name][restart] = dq[restart, j]
        state["prev_threshold"][restart] = params[joint]["threshold"][0]
    legs["ticks_since_good"][restart] = 1.0
    legs["active"] |= restart
    legs["latched"] &= ~restart


# --------------------------------------------------------------------------- the filter


@njit(cache=True)
def kalman_predict(x, variance, u, process_var):
    """Eq. 3 with g affine: x' = x + u, C_p' = C_p + N_p (one joint; N*m, (N*m)^2)."""
    return x + u, variance + process_var


@njit(cache=True)
def kalman_update(x, variance, z, measurement_var):
    """Eq. 6-8 for one joint: K = C_p'/(C_p' + N_m), x = x' + K (z - x'), C_p = (1 - K) C_p'."""
    gain = variance / (variance + measurement_var)
    return x + gain * (z - x), (1.0 - gain) * variance


# --------------------------------------------------------------------------- the impact


@njit(cache=True)
def dead_band(gap, threshold):
    """Signed torque excess sign(gap) * max(0, |gap| - T_thr), N*m; |.| is eq. 9's T_diff."""
    return np.sign(gap) * np.maximum(0.0, abs(gap) - threshold)


@njit(cache=True)
def lever_arm(t_diff, link):
    """Eq. 10, one joint: the torque excess over the link it drives, N."""
    return t_diff / link


@njit(cache=True)
def is_impact(intensity):
    """The paper's rule, per joint: a collision when an element of F (eq. 10) is > 0."""
    return intensity > 0.0


@njit(cache=True)
def leg_jacobian(q_hip, q_knee, link1, link2):
    """The foot Jacobian d(x, z)/d(q_hip, q_knee) of one leg, m/rad, as (j00, j01, j10, j11)
    (``estimator.kinematics.jacobian`` for scalars, compiled)."""
    c12, s12 = np.cos(q_hip + q_knee), np.sin(q_hip + q_knee)
    return (-link1 * np.cos(q_hip) - link2 * c12, -link2 * c12,
            link1 * np.sin(q_hip) + link2 * s12, link2 * s12)


@njit(cache=True)
def foot_force(q_hip, q_knee, excess_hip, excess_knee, link1, link2, min_abs_det):
    """(f_x, f_z) N = -J(q)^-T dT, or (0, 0) where |det J| < ``min_abs_det`` m^2.

    A static foot force f needs joint torque -J^T f from the motors, so the motors' surplus
    dT maps back to f = -J^-T dT (explicit 2x2 inverse).
    """
    j00, j01, j10, j11 = leg_jacobian(q_hip, q_knee, link1, link2)
    det = j00 * j11 - j01 * j10
    if not abs(det) >= min_abs_det:
        return 0.0, 0.0
    return (-(j11 * excess_hip - j10 * excess_knee) / det,
            -(-j01 * excess_hip + j00 * excess_knee) / det)


# --------------------------------------------------------------------------- one leg's tick

UNITS_OK, BAD_ANGLE, BAD_VELOCITY = 0, 1, 2


@njit(cache=True)
def unit_status(q, dq, params):
    """``UNITS_OK``, or ``BAD_ANGLE`` / ``BAD_VELOCITY`` if a finite q (n, 2) rad or dq
    (n, 2) rad/s is beyond the record's limits (degrees, rpm, motor-side units)."""
    for i in range(q.shape[0]):
        for j in range(2):
            if np.isfinite(q[i, j]) and abs(q[i, j]) > params.max_abs_angle:
                return BAD_ANGLE
            if np.isfinite(dq[i, j]) and abs(dq[i, j]) > params.max_abs_velocity:
                return BAD_VELOCITY
    return UNITS_OK


@njit(cache=True)
def read_encoders(q_hip, q_knee, dq_hip, dq_knee, leg):
    """(ok, q_hip, q_knee, dq_hip, dq_knee): this tick's joint state (rad, rad/s), or the
    leg's last good one where any value is NaN/inf (``ok`` False: an encoder dropped out)."""
    if np.isfinite(q_hip) and np.isfinite(q_knee) and np.isfinite(dq_hip) and np.isfinite(dq_knee):
        return True, q_hip, q_knee, dq_hip, dq_knee
    return False, leg.hip.prev_q, leg.knee.prev_q, leg.hip.prev_dq, leg.knee.prev_dq


@njit(cache=True)
def joint_acceleration(dq_hip, dq_knee, leg, params):
    """(ddq_hip, ddq_knee) rad/s^2 = (dq - dq[k-n]) / (n dt), n = ``accel_window``, the
    torque model's acceleration input. After dropped samples the difference spans the ticks
    since the last good one (exact for n = 1; for n > 1 the older samples are taken one tick
    apart, which overstates the span's length by the dropouts among them)."""
    n = params.accel_window
    hip, knee = leg.hip, leg.knee
    if n == 1:
        old_hip, old_knee = hip.prev_dq, knee.prev_dq
    elif n == 2:
        old_hip, old_knee = hip.dq_lag2, knee.dq_lag2
    elif n == 3:
        old_hip, old_knee = hip.dq_lag3, knee.dq_lag3
    else:
        old_hip, old_knee = hip.dq_lag4, knee.dq_lag4
    span = params.dt * (n - 1 + leg.ticks_since_good)
    return (dq_hip - old_hip) / span, (dq_knee - old_knee) / span


@njit(cache=True)
def filter_joint(joint, joint_params, predicted, measured, running, fuse):
    """One joint's closed-form UKF tick (a ``JOINT_STATE`` record, in place): predict with
    u = T_p - T_p[k-1] where ``running``, then fuse ``measured`` (N*m) where also ``fuse``."""
    if running:
        x, variance = kalman_predict(joint.filtered, joint.variance,
                                     predicted - joint.prev_predicted, joint_params.process_var)
        if fuse:
            x, variance = kalman_update(x, variance, measured, joint_params.measurement_var)
        joint.filtered, joint.variance = x, variance
    joint.prev_predicted = predicted


class LegOutputs(NamedTuple):
    """One leg's row of ``TickOutputs``, as scalars (units as there)."""

    force_x: float
    force_z: float
    force_magnitude: float
    intensity_hip: float
    intensity_knee: float
    detected: bool
    predicted_hip: float
    predicted_knee: float
    filtered_hip: float
    filtered_knee: float
    measured_hip: float
    measured_knee: float
    variance_hip: float
    variance_knee: float
    measurement_used: bool
    active: bool
    threshold_hip: float
    threshold_knee: float


@njit(cache=True)
def state_threshold(base, slopes, origin, inputs):
    """The state-dependent T_thr, N*m: ``base`` + sum_m slopes[m] * |inputs[2 + m] -
    origin[m]|, over the model inputs after the angles (|dq|, |ddq|, the body features'
    departure from rest). All slopes 0 is the paper's fixed rule."""
    value = base
    for m in range(slopes.shape[0]):
        if slopes[m] != 0.0:
            value += slopes[m] * abs(inputs[2 + m] - origin[m])
    return value


@njit(cache=True)
def advance_leg(leg, params, encoders_ok, q_hip, q_knee, dq_hip, dq_knee, tp_hip, tp_knee,
                reading_hip, reading_knee, threshold_hip, threshold_knee):
    """Advance one leg (a ``LEG_STATE`` record, in place) by a tick; its ``LegOutputs``.

    ``q_*``, ``dq_*``: the joint state from ``read_encoders``; ``tp_*``: T_p, N*m (ignored
    when ``encoders_ok`` is False: T_p holds); ``reading_*``: the driver's reading, NaN/inf
    where missing; ``threshold_*``: this tick's T_thr, N*m (``state_threshold``; held too
    when ``encoders_ok`` is False). The filter runs while the leg is active (and, in swing
    mode, not latched); a joint with a missing reading (or a leg whose encoders dropped out)
    runs the prediction only and reports a NaN measured torque.
    """
    hip, knee = leg.hip, leg.knee
    if not encoders_ok:
        tp_hip, tp_knee = hip.prev_predicted, knee.prev_predicted
        threshold_hip, threshold_knee = hip.prev_threshold, knee.prev_threshold
    hip.prev_threshold, knee.prev_threshold = threshold_hip, threshold_knee
    running = leg.active and not (params.swing_mode and leg.latched)
    z_hip = reading_hip * params.measurement_scale
    z_knee = reading_knee * params.measurement_scale
    fuse_hip = encoders_ok and np.isfinite(z_hip)
    fuse_knee = encoders_ok and np.isfinite(z_knee)
    filter_joint(hip, params.hip, tp_hip, z_hip, running, fuse_hip)
    filter_joint(knee, params.knee, tp_knee, z_knee, running, fuse_knee)
    if encoders_ok:
        shift_rates(hip)
        shift_rates(knee)
    hip.prev_q, knee.prev_q, hip.prev_dq, knee.prev_dq = q_hip, q_knee, dq_hip, dq_knee
    leg.ticks_since_good = 1.0 if encoders_ok else leg.ticks_since_good + 1.0
    # Eq. 9-10 and the foot force; a leg never reset reports no impact.
    excess_hip, excess_knee = 0.0, 0.0
    if leg.active:
        excess_hip = dead_band(hip.filtered - tp_hip, threshold_hip)
        excess_knee = dead_band(knee.filtered - tp_knee, threshold_knee)
    intensity_hip = lever_arm(abs(excess_hip), params.link1)
    intensity_knee = lever_arm(abs(excess_knee), params.link2)
    force_x, force_z = foot_force(q_hip, q_knee, excess_hip, excess_knee, params.link1,
                                  params.link2, params.min_abs_det)
    row = LegOutputs(
        force_x, force_z, np.hypot(force_x, force_z), intensity_hip, intensity_knee,
        is_impact(intensity_hip) or is_impact(intensity_knee), tp_hip, tp_knee,
        hip.filtered, knee.filtered, z_hip if fuse_hip else np.nan,
        z_knee if fuse_knee else np.nan, hip.variance, knee.variance,
        fuse_hip and fuse_knee and running, running, threshold_hip, threshold_knee,
    )
    return swing_latch(leg, row) if params.swing_mode else row


@njit(cache=True)
def shift_rates(joint):
    """Age a joint's good-rate history by one sample (before ``prev_dq`` takes the new one)."""
    joint.dq_lag4, joint.dq_lag3, joint.dq_lag2 = joint.dq_lag3, joint.dq_lag2, joint.prev_dq


@njit(cache=True)
def swing_latch(leg, row):
    """The paper's swing lifecycle: the filter stops at the first detection, and the leg
    reports that tick's ``row`` (kept in the ``held_*`` fields) until the next reset."""
    if row.detected and not leg.latched:
        leg.latched = True
        leg.held_force_x, leg.held_force_z = row.force_x, row.force_z
        hold_joint(leg.hip, row.intensity_hip, row.predicted_hip, row.filtered_hip,
                   row.measured_hip, row.variance_hip, row.threshold_hip)
        hold_joint(leg.knee, row.intensity_knee, row.predicted_knee, row.filtered_knee,
                   row.measured_knee, row.variance_knee, row.threshold_knee)
        return LegOutputs(
            row.force_x, row.force_z, row.force_magnitude, row.intensity_hip,
            row.intensity_knee, True, row.predicted_hip, row.predicted_knee, row.filtered_hip,
            row.filtered_knee, row.measured_hip, row.measured_knee, row.variance_hip,
            row.variance_knee, row.measurement_used, False, row.threshold_hip,
            row.threshold_knee,
        )
    if leg.latched:  # a stopped leg uses no measurement
        hip, knee = leg.hip, leg.knee
        return LegOutputs(
            leg.held_force_x, leg.held_force_z, np.hypot(leg.held_force_x, leg.held_force_z),
            hip.held_intensity, knee.held_intensity, True, hip.held_predicted,
            knee.held_predicted, hip.held_filtered, knee.held_filtered, hip.held_measured,
            knee.held_measured, hip.held_variance, knee.held_variance, False, False,
            hip.held_threshold, knee.held_threshold,
        )
    return row


@njit(cache=True)
def hold_joint(joint, intensity, predicted, filtered, measured, variance, threshold):
    """Keep a joint's outputs of the detecting tick in its ``held_*`` fields."""
    joint.held_intensity, joint.held_predicted = intensity, predicted
    joint.held_filtered, joint.held_measured, joint.held_variance = filtered, measured, variance
    joint.held_threshold = threshold


def empty_outputs(lead: tuple[int, ...]) -> TickOutputs:
    """``TickOutputs`` with leading shape ``lead``, (n,) or (ticks, n), to be filled by the
    kernels; the covariance's off-diagonals are 0 (N_p and N_m are diagonal).

    Allocated here rather than inside the kernels: returning ten arrays from compiled code
    costs ~1 us each, allocating them in numpy ~0.2 us.
    """
    float2, flag = lead + (2,), np.bool_
    return TickOutputs(
        np.empty(float2), np.empty(lead), np.empty(float2), np.empty(lead, flag),
        np.empty(float2), np.empty(float2), np.empty(float2), np.zeros(lead + (2, 2)),
        np.empty(lead, flag), np.empty(lead, flag), np.empty(float2),
    )


@njit(cache=True)
def outputs_at(block, t):
    """Tick ``t`` of a (ticks, n) ``TickOutputs`` block, as views."""
    return TickOutputs(
        block.force[t], block.force_magnitude[t], block.intensity[t], block.detected[t],
        block.predicted_torque[t], block.filtered_torque[t], block.measured_torque[t],
        block.covariance[t], block.measurement_used[t], block.active[t], block.threshold[t],
    )
