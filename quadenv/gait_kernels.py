"""The gait's per-tick formulas, compiled with numba: swing curve, inverse kinematics, rates.

A block of 25 ticks x 4 legs through numpy pays ~1-4 us per array operation, about a hundred
of them per block (the trot's targets cost ~11 us per control tick that way, the event
trot's plan more); these loops do the same arithmetic once per element. Each formula is
written in the same order of operations as its numpy reference
(``swing.joint_targets_reference``, ``TrotGenerator.advance_reference``,
``EventTrot.plan_reference``); they agree to the last bits, not bit for bit:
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

from estimator.tick import leg_jacobian, refresh_cache_of

refresh_cache_of(__file__)  # the kernels embed leg_jacobian: recompile when tick.py changes

# Rows of the (TROT_ROWS, ticks, 4, 2) output of ``trot_block`` and ``event_plan_block``.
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
        j00, j01, j10, j11 = leg_jacobian(th, tk, link1, link2)
        det = j00 * j11 - j01 * j10
        i00, i01, i10, i11 = j11 / det, -j01 / det, -j10 / det, j00 / det
        wh = i00 * vel[i, 0] + i01 * vel[i, 1]
        wk = i10 * vel[i, 0] + i11 * vel[i, 1]
        dq[i, 0], dq[i, 1] = wh, wk
        w12 = wh + wk
        # J'(q, dq) dq from J's entries: l1 s1 = j10 - j11, l2 s12 = j11, l1 c1 = j01 - j00,
        # l2 c12 = -j01.
        ax = (j10 - j11) * (wh * wh) + j11 * (w12 * w12)
        az = (j01 - j00) * (wh * wh) - j01 * (w12 * w12)
        rx, rz = acc[i, 0] - ax, acc[i, 1] - az
        ddq[i, 0] = i00 * rx + i01 * rz
        ddq[i, 1] = i10 * rx + i11 * rz
    return worst


@njit(cache=True, error_model="numpy")
def solve_into(motion, link1, link2, out):
    """Joint targets for the foot motion ``motion`` (3, n, 2) (position, velocity,
    acceleration of tick k = i // 4, leg i % 4) into ``out`` (TROT_ROWS, n // 4, 4, 2);
    returns the ``leg_targets`` reach flag."""
    n = motion.shape[1]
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
    return solve_into(motion, link1, link2, out)


@njit(cache=True, error_model="numpy")
def event_plan_block(first_tick, dt, n_ticks, decay, previous, target, period, swing_fraction,
                     stance_depth, foot_x, settle_time, search_depth, search_speed, events,
                     max_reach, link1, link2, anchor, anchor_time, search_start, lift_off,
                     next_lift_off, swing_start, swing_end, start_point, extra_clearance,
                     out, swing, fraction, times, blended, new_cycle, start):
    """The event trot's plan for ``n_ticks`` ticks (``EventTrot.plan``; its docstring and
    ``plan_reference`` give the rules). State arrays are per leg, (4,) or (4, 2), read only.

    Writes ``out`` (TROT_ROWS, n, 4, 2) (foot, velocity, acceleration, q_des, dq_des),
    ``swing``, ``fraction``, ``new_cycle`` (n, 4), ``times`` (n,), ``blended`` (n, 4, 3) and
    ``start`` (n, 4, 2); returns the leg_targets reach flag (-1.0 = all in reach).
    """
    t_swing = swing_fraction * period
    eps = 0.5 * dt
    n = n_ticks * 4
    motion = np.empty((3, n, 2))
    stance = np.empty((n_ticks, 4, 4))  # x, z, vx, vz
    # Pass 1: the parameters and the stance line on every tick (a new swing starts where
    # the stance ended, at the leg's liftoff tick).
    for k in range(n_ticks):
        times[k] = (first_tick + k + 1) * dt
        factor = decay ** float(k + 1)
        t = times[k]
        for leg in range(4):
            for j in range(3):
                blended[k, leg, j] = target[leg, j] + (previous[leg, j] - target[leg, j]) * factor
            length, offset = blended[k, leg, 1], blended[k, leg, 2]
            a_x = foot_x - 0.5 * length
            b_z = -stance_depth + offset
            anchored = not np.isnan(anchor_time[leg])
            x0 = anchor[leg, 0] if anchored else foot_x + 0.5 * length
            z0 = anchor[leg, 1] if anchored else b_z
            t0 = anchor_time[leg] if anchored else swing_end[leg]
            span = max(next_lift_off[leg] - t0, dt)
            sigma = _clip01((t - t0) / span)
            st_x = x0 + (a_x - x0) * sigma
            st_vx = (a_x - x0) / span if (t >= t0 - eps and t < next_lift_off[leg] - eps) else 0.0
            st_z, st_vz = z0, 0.0
            if events:
                ramp = _clip01((t - t0) / settle_time)
                if anchored:
                    st_z = z0 + (b_z - z0) * ramp
                    if ramp > 0 and ramp < 1:
                        st_vz = (b_z - z0) / settle_time
                searching = (not anchored) or not np.isnan(search_start[leg])
                since = t - (search_start[leg] if anchored else swing_end[leg])
                floor = min(b_z - search_depth, st_z)
                drop = search_speed * since if (searching and since > 0) else 0.0
                st_z = max(st_z - drop, floor)
                if searching and since > 0 and st_z > floor:
                    st_vz = st_vz - search_speed
            stance[k, leg, 0], stance[k, leg, 1] = st_x, st_z
            stance[k, leg, 2], stance[k, leg, 3] = st_vx, st_vz
            new_cycle[k, leg] = t >= next_lift_off[leg] - eps
    # Pass 2: the swing in flight, or the next cycle's from the stance's end.
    limit = max_reach * (link1 + link2)
    for leg in range(4):
        liftoff_tick = 0
        for k in range(n_ticks):
            if times[k] >= next_lift_off[leg] - eps:
                liftoff_tick = k
                break
        at = max(liftoff_tick - 1, 0)
        for k in range(n_ticks):
            i = k * 4 + leg
            t = times[k]
            clearance, length, offset = blended[k, leg, 0], blended[k, leg, 1], blended[k, leg, 2]
            b_x, b_z = foot_x + 0.5 * length, -stance_depth + offset
            rolled = new_cycle[k, leg]
            if rolled:
                sx, sz = foot_x - 0.5 * blended[at, leg, 1], stance[at, leg, 1]
                seg_start, seg_end = next_lift_off[leg], next_lift_off[leg] + t_swing
                extra = 0.0
            else:
                sx, sz = start_point[leg, 0], start_point[leg, 1]
                seg_start, seg_end = swing_start[leg], swing_end[leg]
                extra = extra_clearance[leg]
            start[k, leg, 0], start[k, leg, 1] = sx, sz
            in_swing = rolled or t < swing_end[leg] - eps
            swing[k, leg] = in_swing
            if in_swing:
                duration = max(seg_end - seg_start, dt)
                s, ds, dds = minimum_jerk(t - seg_start, duration)
                bezier_point(sx, sz, b_x, b_z, clearance + extra, s, ds, dds, motion, i)
                liftoff = next_lift_off[leg] if rolled else lift_off[leg]
                fraction[k, leg] = (t - liftoff) / t_swing
            else:
                motion[0, i, 0], motion[0, i, 1] = stance[k, leg, 0], stance[k, leg, 1]
                motion[1, i, 0], motion[1, i, 1] = stance[k, leg, 2], stance[k, leg, 3]
                motion[2, i, 0], motion[2, i, 1] = 0.0, 0.0
                fraction[k, leg] = 1.0
            # Beyond MAX_REACH (a deep search, a reflex behind a stretched leg): pulled in,
            # at rest (a stretched leg is singular).
            radius = math.hypot(motion[0, i, 0], motion[0, i, 1])
            if radius > limit:
                scale = limit / max(radius, 1e-9)
                motion[0, i, 0] *= scale
                motion[0, i, 1] *= scale
                for row in (1, 2):
                    motion[row, i, 0], motion[row, i, 1] = 0.0, 0.0
    return solve_into(motion, link1, link2, out)
