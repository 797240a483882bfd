"""Compiled block kernels: ``estimator.tick``'s per-leg functions looped over legs and ticks.

Two ways to get T_p, one tick specification:

* ``fused_step`` / ``fused_run`` evaluate the MLP inside the loop, leg by leg (small batches:
  numpy would pay ~1 us of dispatch per array operation);
* ``torque_model_inputs`` + any torque model's ``predict_torque`` + ``advance_legs`` leave
  T_p to numpy (large batches, where BLAS and numpy's tanh win; other torque models).

Arrays are flattened over legs: q, dq, measured (n, 2); ``legs`` is a ``LEG_STATE`` array
(n,), updated in place; ``params`` a 1-element ``TICK_PARAMS`` array; the ``out_*`` arguments
are the fields of a ``TickOutputs`` from ``tick.empty_outputs``, filled in place (passed one
by one: numba checks a tuple argument's type ~10x slower than an array's). Entry points that
check units return ``tick.unit_status``'s code: when it is not ``UNITS_OK`` nothing changed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from estimator.tick import (
    UNITS_OK,
    TickOutputs,
    advance_leg,
    joint_acceleration,
    outputs_at,
    read_encoders,
    refresh_cache_of,
    state_threshold,
    unit_status,
)

refresh_cache_of(__file__)


class MlpWeights(NamedTuple):
    """An MLP with equal hidden widths, weights transposed to (fan_out, fan_in).

    The input normalisation is folded into ``w_in``, ``b_in`` and the output scaling into
    ``w_out``, ``b_out``, which give T_p in N*m.
    """

    w_in: np.ndarray  # (width, n_inputs)
    b_in: np.ndarray  # (width,)
    w_hidden: np.ndarray  # (n_hidden - 1, width, width)
    b_hidden: np.ndarray  # (n_hidden - 1, width)
    w_out: np.ndarray  # (2, width)
    b_out: np.ndarray  # (2,)


def mlp_weights(layers: list[tuple[np.ndarray, np.ndarray]], output_scale: float) -> MlpWeights:
    """``MlpWeights`` from (weight (fan_in, fan_out), bias) layers; outputs times
    ``output_scale`` (e.g. N*m per A)."""
    width = layers[0][0].shape[1]
    hidden = layers[1:-1]
    return MlpWeights(
        np.ascontiguousarray(layers[0][0].T), np.ascontiguousarray(layers[0][1]),
        np.ascontiguousarray(np.stack([w.T for w, _ in hidden]) if hidden
                             else np.zeros((0, width, width))),
        np.ascontiguousarray(np.stack([b for _, b in hidden]) if hidden
                             else np.zeros((0, width))),
        np.ascontiguousarray(layers[-1][0].T * output_scale),
        np.ascontiguousarray(layers[-1][1] * output_scale),
    )


# exp(r) = sum r^k / k! to k = 13: below 1e-17 relative for |r| <= ln 2 / 2.
_EXP_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(14))
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10  # ln 2 = HI + LO
_INV_LN2 = 1.0 / math.log(2.0)
_TANH_CLIP = 40.0  # |2 z| beyond it: tanh(z) is +-1 to double precision


@njit(cache=True, fastmath={"contract"})
def _tanh_inplace(z, bits):
    """z = tanh(z) in place, (width,), within 3.4e-16 (absolute) of numpy's tanh; ``bits``
    (width,) int64 scratch.

    1 - 2 / (e^2z + 1) with e^2z = 2^k e^r (2z = k ln 2 + r, e^r by its Taylor series, 2^k
    from its bit pattern): no libm call, so LLVM vectorises the loop, ~2x faster than
    calling exp per unit.
    """
    scale = bits.view(np.float64)
    for m in range(z.shape[0]):
        v = min(max(2.0 * z[m], -_TANH_CLIP), _TANH_CLIP)
        k = np.floor(v * _INV_LN2 + 0.5)
        r = (v - k * _LN2_HI) - k * _LN2_LO
        p = _EXP_TAYLOR[13]
        for c in range(12, -1, -1):
            p = p * r + _EXP_TAYLOR[c]
        bits[m] = (np.int64(k) + 1023) << 52  # the float64 2^k
        z[m] = p
    for m in range(z.shape[0]):
        z[m] = 1.0 - 2.0 / (z[m] * scale[m] + 1.0)


@njit(cache=True, fastmath={"reassoc", "contract"})
def _dot(a, b):
    # reassoc lets LLVM vectorise the sum (results differ from numpy's order by ~1e-16).
    acc = 0.0
    for m in range(a.shape[0]):
        acc += a[m] * b[m]
    return acc


@njit(cache=True)
def mlp_torques(weights, inputs, predicted):
    """T_p = MLP(inputs) for n legs: inputs (n, n_inputs) -> ``predicted`` (n, 2) N*m."""
    width = weights.w_in.shape[0]
    h, h2, bits = np.empty(width), np.empty(width), np.empty(width, np.int64)
    for i in range(inputs.shape[0]):
        x = inputs[i]
        for k in range(width):
            h[k] = weights.b_in[k] + _dot(weights.w_in[k], x)
        _tanh_inplace(h, bits)
        for layer in range(weights.w_hidden.shape[0]):
            for k in range(width):
                h2[k] = weights.b_hidden[layer, k] + _dot(weights.w_hidden[layer, k], h)
            _tanh_inplace(h2, bits)
            h, h2 = h2, h
        predicted[i, 0] = weights.b_out[0] + _dot(weights.w_out[0], h)
        predicted[i, 1] = weights.b_out[1] + _dot(weights.w_out[1], h)


@njit(cache=True)
def write_model_inputs(q, dq, body, params, legs, inputs):
    """The torque model's inputs for this tick into ``inputs`` (n, 4, 6 or 10): (q, dq),
    then ddq, then the IMU's body features ``body`` (n, n_body) (n_body may be 0), the leg's
    held state where an encoder dropped out. Returns (n,) bool: False where an encoder
    dropped out or a body feature is not finite (that leg holds T_p). Changes no state."""
    ok = np.empty(q.shape[0], np.bool_)
    n_body = body.shape[1]
    for i in range(q.shape[0]):
        leg = legs[i]
        good, q0, q1, dq0, dq1 = read_encoders(q[i, 0], q[i, 1], dq[i, 0], dq[i, 1], leg)
        inputs[i, 0], inputs[i, 1], inputs[i, 2], inputs[i, 3] = q0, q1, dq0, dq1
        column = 4
        if params.uses_acceleration:
            inputs[i, 4], inputs[i, 5] = joint_acceleration(dq0, dq1, leg, params)
            column = 6
        for m in range(n_body):
            value = body[i, m]
            good = good and np.isfinite(value)
            inputs[i, column + m] = value if np.isfinite(value) else 0.0
        ok[i] = good
    return ok


@njit(cache=True)
def advance_legs_given_torque(q, dq, measured, predicted, inputs, ok, slopes, origin, params,
                              legs, out):
    """``tick.advance_leg`` for n legs given T_p (n, 2) N*m and the model inputs (n, k)
    with their ``ok`` flags (``write_model_inputs``); T_thr from ``tick.state_threshold``
    with ``slopes`` (2, k - 2) and ``origin`` (k - 2,). Fills the ``TickOutputs``."""
    # The rows are written here, not in a per-leg function: passing arrays to a function
    # costs numba two atomic reference-count updates per array per call.
    for i in range(q.shape[0]):
        leg = legs[i]
        _, q0, q1, dq0, dq1 = read_encoders(q[i, 0], q[i, 1], dq[i, 0], dq[i, 1], leg)
        x = inputs[i]
        row = advance_leg(leg, params, ok[i], q0, q1, dq0, dq1, predicted[i, 0],
                          predicted[i, 1], measured[i, 0], measured[i, 1],
                          state_threshold(params.hip.threshold, slopes[0], origin, x),
                          state_threshold(params.knee.threshold, slopes[1], origin, x))
        out.force[i, 0], out.force[i, 1] = row.force_x, row.force_z
        out.force_magnitude[i] = row.force_magnitude
        out.intensity[i, 0], out.intensity[i, 1] = row.intensity_hip, row.intensity_knee
        out.detected[i] = row.detected
        out.predicted_torque[i, 0] = row.predicted_hip
        out.predicted_torque[i, 1] = row.predicted_knee
        out.filtered_torque[i, 0], out.filtered_torque[i, 1] = row.filtered_hip, row.filtered_knee
        out.measured_torque[i, 0], out.measured_torque[i, 1] = row.measured_hip, row.measured_knee
        out.covariance[i, 0, 0], out.covariance[i, 1, 1] = row.variance_hip, row.variance_knee
        out.measurement_used[i] = row.measurement_used
        out.active[i] = row.active
        out.threshold[i, 0], out.threshold[i, 1] = row.threshold_hip, row.threshold_knee


@njit(cache=True)
def _fused_tick(q, dq, body, measured, weights, slopes, origin, params, legs, out, inputs,
                predicted):
    ok = write_model_inputs(q, dq, body, params, legs, inputs)
    mlp_torques(weights, inputs, predicted)
    advance_legs_given_torque(q, dq, measured, predicted, inputs, ok, slopes, origin, params,
                              legs, out)


@njit(cache=True)
def fused_step(q, dq, body, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, slopes,
               origin, params, legs, out_force, out_force_magnitude, out_intensity,
               out_detected, out_predicted, out_filtered, out_measured, out_covariance,
               out_used, out_active, out_threshold):
    """One tick for n legs, T_p from the MLP (``MlpWeights`` fields); q, dq, measured
    (n, 2), body (n, n_body); fills the (n, ...) ``out_*`` arrays. Returns the unit status
    (when bad, nothing changed)."""
    p = params[0]
    status = unit_status(q, dq, p)
    if status == UNITS_OK:
        out = TickOutputs(out_force, out_force_magnitude, out_intensity, out_detected,
                          out_predicted, out_filtered, out_measured, out_covariance, out_used,
                          out_active, out_threshold)
        weights = MlpWeights(w_in, b_in, w_hidden, b_hidden, w_out, b_out)
        n = q.shape[0]
        _fused_tick(q, dq, body, measured, weights, slopes, origin, p, legs, out,
                    np.empty((n, w_in.shape[1])), np.empty((n, 2)))
    return status


@njit(cache=True)
def fused_run(q, dq, body, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, slopes,
              origin, params, legs, out_force, out_force_magnitude, out_intensity,
              out_detected, out_predicted, out_filtered, out_measured, out_covariance,
              out_used, out_active, out_threshold):
    """``fused_step`` over a block: q, dq, measured (T, n, 2), body (T, n, n_body), outputs
    (T, n, ...). The whole block's units are checked first. Returns the unit status."""
    p = params[0]
    status = block_unit_status(q, dq, params)
    if status == UNITS_OK:
        block = TickOutputs(out_force, out_force_magnitude, out_intensity, out_detected,
                            out_predicted, out_filtered, out_measured, out_covariance, out_used,
                            out_active, out_threshold)
        weights = MlpWeights(w_in, b_in, w_hidden, b_hidden, w_out, b_out)
        n = q.shape[1]
        inputs, predicted = np.empty((n, w_in.shape[1])), np.empty((n, 2))
        for t in range(q.shape[0]):
            _fused_tick(q[t], dq[t], body[t], measured[t], weights, slopes, origin, p, legs,
                        outputs_at(block, t), inputs, predicted)
    return status


@njit(cache=True)
def torque_model_inputs(q, dq, body, n_inputs, params, legs):
    """(status, the torque model's inputs (n, ``n_inputs``), their ok flags (n,)) for
    ``advance_legs``; changes no state."""
    p = params[0]
    inputs = np.zeros((q.shape[0], n_inputs))
    ok = np.zeros(q.shape[0], np.bool_)
    status = unit_status(q, dq, p)
    if status == UNITS_OK:
        ok = write_model_inputs(q, dq, body, p, legs, inputs)
    return status, inputs, ok


@njit(cache=True)
def advance_legs(q, dq, measured, predicted, inputs, ok, slopes, origin, params, legs,
                 out_force, out_force_magnitude, out_intensity, out_detected, out_predicted,
                 out_filtered, out_measured, out_covariance, out_used, out_active,
                 out_threshold):
    """One tick for n legs given T_p (n, 2) N*m, computed by a torque model from
    ``torque_model_inputs`` (which checks the units); fills the (n, ...) ``out_*`` arrays."""
    out = TickOutputs(out_force, out_force_magnitude, out_intensity, out_detected,
                      out_predicted, out_filtered, out_measured, out_covariance, out_used,
                      out_active, out_threshold)
    advance_legs_given_torque(q, dq, measured, predicted, inputs, ok, slopes, origin,
                              params[0], legs, out)


@njit(cache=True)
def block_unit_status(q, dq, params):
    """``tick.unit_status`` over a block q, dq (T, n, 2): the first bad tick's status."""
    for t in range(q.shape[0]):
        status = unit_status(q[t], dq[t], params[0])
        if status != UNITS_OK:
            return status
    return UNITS_OK


@njit(cache=True)
def body_features(gyro, accel, hip_offsets, before, window_time, out):
    """``estimator.body.leg_body_features``'s formula, compiled (numpy pays ~1 us for each
    of its ~40 small-array operations, ~80 us a call; the env calls it per sub-block):
    gyro, accel (T, 3), hip_offsets (legs, 3), before (window, 3) the readings preceding
    the block, ``window_time`` = window * dt s; fills ``out`` (T, legs, 4)."""
    window = before.shape[0]
    for k in range(gyro.shape[0]):
        wx, wy, wz = gyro[k, 0], gyro[k, 1], gyro[k, 2]
        lag = before[k] if k < window else gyro[k - window]
        ax = (wx - lag[0]) / window_time
        ay = (wy - lag[1]) / window_time
        az = (wz - lag[2]) / window_time
        for leg in range(hip_offsets.shape[0]):
            rx, ry, rz = hip_offsets[leg, 0], hip_offsets[leg, 1], hip_offsets[leg, 2]
            cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx  # omega x r
            out[k, leg, 0] = accel[k, 0] + ay * rz - az * ry + wy * cz - wz * cy
            out[k, leg, 1] = accel[k, 2] + ax * ry - ay * rx + wx * cy - wy * cx
            out[k, leg, 2] = wy
            out[k, leg, 3] = ay
