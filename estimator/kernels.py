"""The estimator's control-tick hot path compiled with numba: ANN + filter + impact in one call.

Numerically the same computation as ``ImpactEstimator``'s numpy path (a test holds them
equal); it exists because the numpy path pays ~1 us of dispatch per array operation, about
60 operations per tick. Works on flattened legs: every array is (n_legs, ...).
"""

from __future__ import annotations

import numpy as np
from numba import njit

BAD_ANGLE = 1
BAD_VELOCITY = 2


# Rows of the packed per-leg state array (n_legs, N_STATE_ROWS, 2).
X, VAR, PREV_TP, PREV_DQ, PREV_Q = 0, 1, 2, 3, 4
F_FORCE, F_INTENSITY, F_TP, F_TF, F_TM, F_VAR = 5, 6, 7, 8, 9, 10
N_STATE_ROWS = 11
# Entries of the parameter vector.
P_DT, P_SCALE, P_LINK1, P_LINK2, P_MIN_DET, P_MAX_ANGLE, P_MAX_VELOCITY = 0, 1, 2, 3, 4, 5, 6
P_Q0, P_Q1, P_R0, P_R1, P_THR0, P_THR1, P_USE_ACC, P_SWING = 7, 8, 9, 10, 11, 12, 13, 14
N_PARAMS = 15


@njit(cache=True)
def _tanh(v):
    # 1 - 2 / (e^2v + 1): exact to ~3e-16 and about twice as fast as libm's tanh here.
    if v > 20.0:
        return 1.0
    if v < -20.0:
        return -1.0
    return 1.0 - 2.0 / (np.exp(2.0 * v) + 1.0)


@njit(cache=True, fastmath={"reassoc", "contract"})
def _dot(a, b):
    # reassoc lets LLVM vectorise the sum (results differ from numpy's order by ~1e-16).
    acc = 0.0
    for m in range(a.shape[0]):
        acc += a[m] * b[m]
    return acc


@njit(cache=True)
def _leg(i, q, dq, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, params, state,
         flags, out):
    """Advance leg ``i``: the whole tick (ANN, filter, impact, lifecycle) for one leg."""
    force, magnitude, intensity, detected, tp_out, tf_out, tm_out, cov, used, running_out = out
    dt, scale = params[P_DT], params[P_SCALE]
    link1, link2, min_abs_det = params[P_LINK1], params[P_LINK2], params[P_MIN_DET]
    use_acceleration, swing_mode = params[P_USE_ACC] > 0, params[P_SWING] > 0
    n_in = w_in.shape[1]
    width = w_in.shape[0]
    n_hidden = w_hidden.shape[0]
    features = np.empty(n_in)
    h = np.empty(width)
    h2 = np.empty(width)
    state_ok = True
    sample_ok = True
    for j in range(2):
        if not (np.isfinite(q[i, j]) and np.isfinite(dq[i, j])):
            state_ok = False
        if not np.isfinite(measured[i, j]):
            sample_ok = False
    sample_ok = sample_ok and state_ok
    if state_ok:
        qi0, qi1, dqi0, dqi1 = q[i, 0], q[i, 1], dq[i, 0], dq[i, 1]
    else:  # encoders dropped out: hold the last good state
        qi0, qi1 = state[i, PREV_Q, 0], state[i, PREV_Q, 1]
        dqi0, dqi1 = state[i, PREV_DQ, 0], state[i, PREV_DQ, 1]
    # --- T_p = ANN(p_r) (normalisation folded into the first and last layers) ---
    if state_ok:
        features[0], features[1], features[2], features[3] = qi0, qi1, dqi0, dqi1
        if use_acceleration:
            features[4] = (dqi0 - state[i, PREV_DQ, 0]) / dt
            features[5] = (dqi1 - state[i, PREV_DQ, 1]) / dt
        # Weights are stored transposed, (fan_out, fan_in): each unit is a contiguous dot.
        for k in range(width):
            h[k] = _tanh(b_in[k] + _dot(w_in[k], features))
        for layer in range(n_hidden):
            for k in range(width):
                h2[k] = _tanh(b_hidden[layer, k] + _dot(w_hidden[layer, k], h))
            h[:] = h2
        tp0 = b_out[0] + _dot(w_out[0], h)
        tp1 = b_out[1] + _dot(w_out[1], h)
    else:
        tp0, tp1 = state[i, PREV_TP, 0], state[i, PREV_TP, 1]
    # --- the filter (closed-form UKF, per joint) ---
    running = flags[i, 0] and not (swing_mode and flags[i, 1])
    tp = (tp0, tp1)
    for j in range(2):
        if running:
            state[i, X, j] += tp[j] - state[i, PREV_TP, j]
            state[i, VAR, j] += params[P_Q0 + j]
            if state_ok and np.isfinite(measured[i, j]):  # per joint, like the numpy path
                gain = state[i, VAR, j] / (state[i, VAR, j] + params[P_R0 + j])
                state[i, X, j] += gain * (measured[i, j] * scale - state[i, X, j])
                state[i, VAR, j] = (1.0 - gain) * state[i, VAR, j]
    state[i, PREV_TP, 0], state[i, PREV_TP, 1] = tp0, tp1
    state[i, PREV_DQ, 0], state[i, PREV_DQ, 1] = dqi0, dqi1
    state[i, PREV_Q, 0], state[i, PREV_Q, 1] = qi0, qi1
    # --- eq. 9-10 and the Jacobian force ---
    ex = np.empty(2)
    hit = False
    for j in range(2):
        gap = state[i, X, j] - tp[j]
        # A leg never reset has no filter running: it reports no impact.
        mag = max(0.0, abs(gap) - params[P_THR0 + j]) if flags[i, 0] else 0.0
        ex[j] = mag if gap > 0 else -mag
        intensity[i, j] = mag / (link1 if j == 0 else link2)
        if intensity[i, j] > 0.0:
            hit = True
    c1, s1 = np.cos(qi0), np.sin(qi0)
    c12, s12 = np.cos(qi0 + qi1), np.sin(qi0 + qi1)
    j00 = -link1 * c1 - link2 * c12
    j01 = -link2 * c12
    j10 = link1 * s1 + link2 * s12
    j11 = link2 * s12
    det = j00 * j11 - j01 * j10
    if abs(det) >= min_abs_det:
        force[i, 0] = -(j11 * ex[0] - j10 * ex[1]) / det
        force[i, 1] = -(-j01 * ex[0] + j00 * ex[1]) / det
    else:
        force[i, 0] = 0.0
        force[i, 1] = 0.0
    magnitude[i] = np.hypot(force[i, 0], force[i, 1])
    detected[i] = hit
    tp_out[i, 0], tp_out[i, 1] = tp0, tp1
    tf_out[i, 0], tf_out[i, 1] = state[i, X, 0], state[i, X, 1]
    for j in range(2):
        ok = state_ok and np.isfinite(measured[i, j])
        tm_out[i, j] = measured[i, j] * scale if ok else np.nan
        cov[i, j, j] = state[i, VAR, j]
    used[i] = sample_ok and running
    running_out[i] = running
    # --- the paper's swing lifecycle: stop at the first detection, report that tick ---
    if swing_mode:
        if hit and not flags[i, 1]:
            flags[i, 1] = True
            for j in range(2):
                state[i, F_FORCE, j] = force[i, j]
                state[i, F_INTENSITY, j] = intensity[i, j]
                state[i, F_TP, j] = tp_out[i, j]
                state[i, F_TF, j] = tf_out[i, j]
                state[i, F_TM, j] = tm_out[i, j]
                state[i, F_VAR, j] = state[i, VAR, j]
        elif flags[i, 1]:
            for j in range(2):
                force[i, j] = state[i, F_FORCE, j]
                intensity[i, j] = state[i, F_INTENSITY, j]
                tp_out[i, j] = state[i, F_TP, j]
                tf_out[i, j] = state[i, F_TF, j]
                tm_out[i, j] = state[i, F_TM, j]
                cov[i, j, j] = state[i, F_VAR, j]
            magnitude[i] = np.hypot(force[i, 0], force[i, 1])
            detected[i] = True
            used[i] = False
        running_out[i] = flags[i, 0] and not flags[i, 1]


@njit(cache=True)
def _unit_status(q, dq, params):
    for i in range(q.shape[0]):
        for j in range(2):
            if np.isfinite(q[i, j]) and abs(q[i, j]) > params[P_MAX_ANGLE]:
                return BAD_ANGLE
            if np.isfinite(dq[i, j]) and abs(dq[i, j]) > params[P_MAX_VELOCITY]:
                return BAD_VELOCITY
    return 0


@njit(cache=True)
def fused_step(q, dq, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, params,
               state, flags):
    """One tick for n legs; updates ``state`` and ``flags`` in place, returns the outputs.

    q, dq, measured: (n, 2). ``measured * params[P_SCALE]`` is the measured torque (N*m);
    weights are transposed, (fan_out, fan_in), and the output layer gives T_p in N*m.
    ``state``: (n, 11, 2) rows X..F_VAR; ``flags``: (n, 2) bool (active, latched).

    Returns (status, force (n, 2), force magnitude (n,), intensity (n, 2), detected (n,),
    T_p (n, 2), T_f (n, 2), T_m (n, 2), covariance (n, 2, 2), used (n,), running (n,)).
    ``status`` is 0, or BAD_ANGLE / BAD_VELOCITY when an input looks like the wrong unit
    (then nothing has been changed).
    """
    n = q.shape[0]
    out = _empty_outputs(n)
    status = _unit_status(q, dq, params)
    if status == 0:
        for i in range(n):
            _leg(i, q, dq, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, params,
                 state, flags, out)
    return (status,) + out


@njit(cache=True)
def _empty_outputs(n):
    return (
        np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)), np.zeros(n, np.bool_),
        np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2, 2)),
        np.zeros(n, np.bool_), np.zeros(n, np.bool_),
    )


@njit(cache=True)
def fused_run(q, dq, measured, w_in, b_in, w_hidden, b_hidden, w_out, b_out, params,
              state, flags):
    """``fused_step`` over a block of ticks: q, dq, measured (T, n, 2), outputs (T, n, ...).

    Checks the units of the whole block first, so an error leaves the state untouched.
    """
    n_ticks, n = q.shape[0], q.shape[1]
    out = _empty_outputs_run(n_ticks, n)
    status = 0
    for t in range(n_ticks):
        status = _unit_status(q[t], dq[t], params)
        if status != 0:
            return (status,) + out
    for t in range(n_ticks):
        out_t = (out[0][t], out[1][t], out[2][t], out[3][t], out[4][t], out[5][t],
                 out[6][t], out[7][t], out[8][t], out[9][t])
        for i in range(n):
            _leg(i, q[t], dq[t], measured[t], w_in, b_in, w_hidden, b_hidden, w_out, b_out,
                 params, state, flags, out_t)
    return (status,) + out


@njit(cache=True)
def _empty_outputs_run(n_ticks, n):
    return (
        np.zeros((n_ticks, n, 2)), np.zeros((n_ticks, n)), np.zeros((n_ticks, n, 2)),
        np.zeros((n_ticks, n), np.bool_), np.zeros((n_ticks, n, 2)), np.zeros((n_ticks, n, 2)),
        np.zeros((n_ticks, n, 2)), np.zeros((n_ticks, n, 2, 2)), np.zeros((n_ticks, n), np.bool_),
        np.zeros((n_ticks, n), np.bool_),
    )
