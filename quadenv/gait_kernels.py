"""The gait's per-tick formulas, compiled with numba: swing curve, inverse kinematics, rates.

A block of 25 ticks x 4 legs through numpy pays ~1-4 us per array operation, about a hundred
of them per block (the trot's targets cost ~19 us per control tick that way); these loops do
the same arithmetic once per element. Each formula is written in the same order of
operations as its numpy reference (``swing.joint_targets_reference``,
``TrotGenerator.advance_reference``); they agree to the last bits, not bit for bit:
numpy's arccos, arctan2 and power are its own SIMD routines, which round differently from
the C library's in ~5-10 % of arguments (tests/test_gait_kernels.py bounds the gap).

Compiled with numpy's error model: a singular leg (stretched straight) gives inf rates as
numpy would, not ZeroDivisionError; callers raise on the reach flag first.

Units: m, s, rad, rad/s, rad/s^2. Leg plane: (x forward, z up) in the hip frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Per-tick trot inputs and outputs of ``trot_block``, rows of its (ROWS, ticks, 4, 2) output.
T_FOOT, T_VEL, T_ACC, T_Q, T_DQ = range(5)
TROT_ROWS = 5


@njit(cache=True, error_model="numpy")
def _clip01(value):
    return min(max(value, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def _mod1(value):
    """``np.mod(value, 1.0)`` (the floored remainder, in [0, 1))."""
    return value % 1.0  # Python's float remainder: floored, as numpy's


@njit(cache=True, error_model="numpy")
def minimum_jerk(t, duration):
    """Minimum-jerk phase s(t) in [0, 1] over ``duration`` s and its rates (1/s, 1/s^2)."""
    tau = _clip01(t / duration)
    tau2 = tau * tau
    tau3 = tau2 * tau
    s = 10 * tau3 - 15 * tau3 * tau + 6 * tau3 * tau2
    ds = (30 * tau2 - 60 * tau3 + 30 * tau3 * tau) / duration
    dds = (60 * tau - 180 * tau2 + 120 * tau3) / (duration * duration)
    return s, ds, dds


@njit(cache=True, error_model="numpy")
def bezier_axis(p0, p1, p2, p3, s, ds, dds):
    """One axis of the cubic Bezier swing at phase ``s`` (rates ``ds``, ``dds``): position,
    velocity and acceleration."""
    u = 1.0 - s
    pos = u * u * u * p0 + 3 * (u * u) * s * p1 + 3 * u * (s * s) * p2 + s * s * s * p3
    dpos = 3 * (u * u) * (p1 - p0) + 6 * u * s * (p2 - p1) + 3 * (s * s) * (p3 - p2)
    ddpos = 6 * u * (p2 - 2 * p1 + p0) + 6 * s * (p3 - 2 * p2 + p1)
    return pos, dpos * ds, ddpos * (ds * ds) + dpos * dds


@njit(cache=True, error_model="numpy")
def bezier_point(ax, az, bx, bz, clearance, s, ds, dds, out, i):
    """The swing A -> B lifted by ``clearance`` above the higher end (``swing.bezier_swing``)
    at phase ``s``: writes (x, z) position, velocity, acceleration into ``out[0..2, i]``."""
    top = max(az, bz) + clearance
    lift = 4.0 / 3.0 * (top - 0.5 * (az + bz))
    px, vx, accx = bezier_axis(ax, ax + 0.0, bx + 0.0, bx, s, ds, dds)
    pz, vz, accz = bezier_axis(az, az + lift, bz + lift, bz, s, ds, dds)
    out[0, i, 0], out[0, i, 1] = px, pz
    out[1, i, 0], out[1, i, 1] = vx, vz
    out[2, i, 0], out[2, i, 1] = accx, accz


@njit(cache=True, error_model="numpy")
def leg_targets(foot, vel, acc, link1, link2, q, dq, ddq):
    """Joint angles, rates and accelerations for foot motions, rows (n, 2) each
    (``swing.joint_targets``: IK on the knee-forward branch, then the Jacobian).

    Returns the largest squared hip-foot distance among targets out of reach (cos of the
    knee beyond +-(1 + 1e-9)), or -1.0 when every target is in reach; out-of-reach targets
    are solved at the clamped radius.
    """
    worst = -1.0
    for i in range(foot.shape[0]):
        x, z = foot[i, 0], foot[i, 1]
        r2 = x * x + z * z
        cos_knee = (r2 - link1 * link1 - link2 * link2) / (2.0 * link1 * link2)
        if cos_knee > 1.0 + 1e-9 or cos_knee < -1.0 - 1e-9:
            worst = max(worst, r2)
        tk = math.acos(min(max(cos_knee, -1.0), 1.0))
        phi = math.atan2(-x, -z)
        th = phi - math.atan2(link2 * math.sin(tk), link1 + link2 * math.cos(tk))
        q[i, 0], q[i, 1] = th, tk
        c1, s1 = math.cos(th), math.sin(th)
        c12, s12 = math.cos(th + tk), math.sin(th + tk)
        j00 = -link1 * c1 - link2 * c12
        j01 = -link2 * c12
        j10 = link1 * s1 + link2 * s12
        j11 = link2 * s12
        det = j00 * j11 - j01 * j10
        i00, i01, i10, i11 = j11 / det, -j01 / det, -j10 / det, j00 / det
        wh = i00 * vel[i, 0] + i01 * vel[i, 1]
        wk = i10 * vel[i, 0] + i11 * vel[i, 1]
        dq[i, 0], dq[i, 1] = wh, wk
        w12 = wh + wk
        ax = link1 * s1 * (wh * wh) + link2 * s12 * (w12 * w12)
        az = link1 * c1 * (wh * wh) + link2 * c12 * (w12 * w12)
        rx, rz = acc[i, 0] - ax, acc[i, 1] - az
        ddq[i, 0] = i00 * rx + i01 * rz
        ddq[i, 1] = i10 * rx + i11 * rz
    return worst


@njit(cache=True, error_model="numpy")
def trot_block(start_time, dt, n_ticks, decay, previous, target, phase_offset, period,
               swing_fraction, stance_depth, foot_x, link1, link2, out, swing, blended):
    """The trot's targets for ``n_ticks`` ticks (``TrotGenerator.advance``).

    ``previous``, ``target``: the smoothed swing parameters and the command, (4, 3) m;
    ``decay``: the low-pass factor per tick. Writes ``out`` (TROT_ROWS, n, 4, 2) (foot
    position, velocity, acceleration, q_des, dq_des), ``swing`` (n, 4) and ``blended``
    (n, 4, 3); returns the leg_targets reach flag (-1.0 = all in reach).
    """
    t_swing = swing_fraction * period
    t_stance = period - t_swing
    n = n_ticks * 4
    motion = np.empty((3, n, 2))
    for k in range(n_ticks):
        time = start_time + (k + 1) * dt
        factor = decay ** float(k + 1)
        for leg in range(4):
            i = k * 4 + leg
            for j in range(3):
                blended[k, leg, j] = target[leg, j] + (previous[leg, j] - target[leg, j]) * factor
            clearance, length, offset = blended[k, leg, 0], blended[k, leg, 1], blended[k, leg, 2]
            phi = _mod1(time / period + phase_offset[leg])
            in_swing = phi < swing_fraction
            swing[k, leg] = in_swing
            z_td = -stance_depth + offset
            ax, bx = foot_x - 0.5 * length, foot_x + 0.5 * length
            if in_swing:
                s, ds, dds = minimum_jerk(phi * period, t_swing)
                bezier_point(ax, z_td, bx, z_td, clearance, s, ds, dds, motion, i)
            else:
                sigma = _clip01((phi - swing_fraction) / (1.0 - swing_fraction))
                motion[0, i, 0] = bx + (ax - bx) * sigma
                motion[0, i, 1] = z_td + (z_td - z_td) * sigma
                motion[1, i, 0], motion[1, i, 1] = -length / t_stance, 0.0
                motion[2, i, 0], motion[2, i, 1] = 0.0, 0.0
    q, dq, ddq = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    worst = leg_targets(motion[0], motion[1], motion[2], link1, link2, q, dq, ddq)
    for i in range(n):
        k, leg = i // 4, i % 4
        for axis in range(2):
            out[T_FOOT, k, leg, axis] = motion[0, i, axis]
            out[T_VEL, k, leg, axis] = motion[1, i, axis]
            out[T_ACC, k, leg, axis] = motion[2, i, axis]
            out[T_Q, k, leg, axis] = q[i, axis]
            out[T_DQ, k, leg, axis] = dq[i, axis]
    return worst
