"""The event-driven trot of ``QuadImpactEvents-v0``: the trot of ``quadenv.trot`` whose swings
react to contact events read from an impact channel.

The clock still sets each leg's liftoff (the trot's phase offsets, period 0.4 s); contact
events from the channel (the estimated or the true force per leg, one code path) change
what happens between liftoffs:

* **early touchdown**: a contact in the swing's late part (at or after
  ``collision_fraction`` of the nominal swing time), more than ``early_margin`` above the
  planned touchdown, ends the swing; stance starts at the contact height, ``press_depth``
  below it, and returns to the planned touchdown height over ``settle_time`` (the body
  re-levels over its stance feet; the policy moves the plan with the touchdown offset);
* **late touchdown**: no contact when the swing ends: the foot keeps descending at
  ``search_speed`` while it slides back as in stance, at most ``search_depth`` below the
  planned touchdown, until contact (a stance foot that loses contact searches the same way);
* **swing collision**: a contact before ``collision_fraction`` of the swing (a bar, a slab
  edge): a retract-and-lift reflex: the foot target steps back by ``retraction`` at once,
  and a new swing from there reaches ``lift`` above the usual apex and ends up to
  ``extension`` later (the next liftoff stays on the clock, so stance shortens, never below
  ``min_stance``). At most ``max_reflexes`` per swing.

A contact is the channel's force magnitude at or above ``trigger``. The policy sets lift,
retraction, extension and trigger per leg through four extra action dimensions (piecewise
linear, 0 = the defaults below). Events are evaluated once per sub-block of the control
loop (``quadenv.event_env.event_ticks``: 5 control ticks at 1 kHz, 3 at 500 Hz), on every
tick of it: the reaction comes at the sub-block's end. Without a channel
(``events=False``: the blind and currents arms) no event fires and the gait is the
clock's trot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.kinematics import LegGeometry, forward_kinematics
from quadenv import gait_kernels
from quadenv.swing import (
    bezier_swing,
    joint_targets_reference,
    minimum_jerk_phase,
    out_of_reach,
)
from quadenv.trot import LEG_PHASE_OFFSET, TrotParams, map_action, nominal_stance

REFLEX_PARAM_NAMES = ("lift", "retraction", "extension", "trigger")
MAX_REACH = 0.97  # share of the leg's length a foot target may reach (knee >= 28 deg)
N_REFLEX_PARAMS = len(REFLEX_PARAM_NAMES)


@dataclass(frozen=True)
class ReflexParams:
    """Event rules and the range each reflex action component maps to (m, s, N).

    Attributes:
        lift, retraction, extension, trigger: the defaults (action 0): extra apex height of
            a collision's re-planned swing (m), how far it first pulls the foot back (m), how
            much later it may end the swing (s), the channel force that counts as contact (N).
        *_range: (low, high) at action -1 and +1.
        collision_fraction: share of the nominal swing time before which a contact is a
            collision (after it, a touchdown).
        search_speed: descent speed of a late touchdown's search, m/s.
        search_depth: the deepest the search goes below the planned touchdown, m.
        press_depth: the stance target below the touchdown point, m (loads the foot).
        early_margin: a late-swing contact ends the swing only where the foot is this far
            above the planned touchdown, m; nearer, the ground is where planned and the swing
            runs on to it (the plan's last descent is the stance's preload; stopping short
            of it on flat ground lowers the body at every step).
        settle_time: an anchored stance's return from the contact height to the planned
            touchdown height, s.
        confirm_time: a touchdown with no contact on any later sub-block within this time
            is withdrawn and the foot searches on, s.
        min_stance: shortest stance a swing extension leaves, s.
        max_reflexes: collision reflexes per swing.
    """

    lift: float = 0.04
    retraction: float = 0.03
    extension: float = 0.04
    trigger: float = 25.0
    lift_range: tuple[float, float] = (0.0, 0.10)
    retraction_range: tuple[float, float] = (0.0, 0.08)
    extension_range: tuple[float, float] = (0.0, 0.08)
    trigger_range: tuple[float, float] = (5.0, 100.0)
    collision_fraction: float = 0.6
    search_speed: float = 0.5
    search_depth: float = 0.06
    press_depth: float = 0.005
    early_margin: float = 0.02
    settle_time: float = 0.1
    confirm_time: float = 0.03
    min_stance: float = 0.1
    max_reflexes: int = 1

    def __post_init__(self) -> None:
        for name in REFLEX_PARAM_NAMES:
            low, high = getattr(self, f"{name}_range")
            if not low <= getattr(self, name) <= high:
                raise ValueError(f"ReflexParams.{name}={getattr(self, name)} lies outside "
                                 f"{name}_range=({low}, {high})")
        if not (0.0 < self.collision_fraction < 1.0 and self.search_speed >= 0
                and self.search_depth >= 0 and self.min_stance > 0
                and self.max_reflexes >= 0):
            raise ValueError("ReflexParams needs 0 < collision_fraction < 1, search_speed, "
                             "search_depth >= 0, min_stance > 0 and max_reflexes >= 0")

    @property
    def nominal(self) -> np.ndarray:
        """(4,) = (lift m, retraction m, extension s, trigger N) at action 0."""
        return np.array([getattr(self, name) for name in REFLEX_PARAM_NAMES])

    @property
    def ranges(self) -> np.ndarray:
        """(4, 2) = per parameter (low, high)."""
        return np.array([getattr(self, f"{name}_range") for name in REFLEX_PARAM_NAMES])


def action_to_reflex_params(action: np.ndarray, params: ReflexParams) -> np.ndarray:
    """Map an action (4, 4) in [-1, 1] to reflex parameters (4, 4) (see ``map_action``)."""
    return map_action(action, params.nominal, params.ranges)


@dataclass(frozen=True)
class EventBlock:
    """Joint targets for a sub-block of control ticks, leading shape (ticks, 4 legs).

    ``q_des`` rad, ``dq_des`` rad/s, ``foot`` m, each (ticks, 4, 2); ``swing`` (ticks, 4)
    bool, the leg in a swing; ``swing_fraction`` (ticks, 4), time since liftoff over the
    nominal swing time; ``times`` (ticks,) s.
    """

    q_des: np.ndarray
    dq_des: np.ndarray
    foot: np.ndarray
    swing: np.ndarray
    swing_fraction: np.ndarray
    times: np.ndarray
    # The plan's internals ``EventTrot.commit`` reads: blended swing parameters (ticks, 4,
    # 3), the legs whose next cycle has started (ticks, 4), the swing start points.
    _blended: np.ndarray
    _new_cycle: np.ndarray
    _start: np.ndarray

    def ticks(self, begin: int, end: int) -> EventBlock:
        """The ticks [begin, end) of this block (a sub-block; not for ``commit``): views,
        set past the frozen dataclass's per-field ``__init__`` (~10 us a call; the event env
        takes five sub-blocks a step)."""
        block = object.__new__(EventBlock)
        block.__dict__.update({name: value[begin:end] for name, value in self.__dict__.items()})
        return block


@dataclass
class EventCounts:
    """Events per leg since the last ``EventTrot.take_counts`` (each (4,) int)."""

    early_touchdown: np.ndarray
    late_touchdown: np.ndarray
    collision: np.ndarray
    lost_contact: np.ndarray

    @classmethod
    def zeros(cls) -> EventCounts:
        return cls(*(np.zeros(4, np.int64) for _ in range(4)))


class EventTrot:
    """Per-leg trot trajectories with contact events; holds the clock, the smoothed swing
    parameters and each leg's segment (swing, or stance anchored at its touchdown)."""

    def __init__(self, params: TrotParams, reflex: ReflexParams, geometry: LegGeometry,
                 dt: float, events: bool = True) -> None:
        self.params, self.reflex, self.geometry, self.dt = params, reflex, geometry, dt
        self.events = events
        self._decay = float(np.exp(-dt / params.smoothing_time))
        self.reset()

    # --------------------------------------------------------------- state

    def reset(self, phase: float = 0.0) -> None:
        """Restart the clock at cycle ``phase``, nominal parameters, each leg where the
        clock's trot has it."""
        p = self.params
        self.tick = int(round(phase * p.period / self.dt))  # the clock, in control ticks
        self.time = self.tick * self.dt
        self.swing_params = np.tile(p.nominal, (4, 1))
        self.reflex_params = np.tile(self.reflex.nominal, (4, 1))
        t_swing = p.swing_fraction * p.period
        phi = np.mod(self.time / p.period + LEG_PHASE_OFFSET, 1.0)
        self.lift_off = self.time - phi * p.period  # (4,) s, this cycle's liftoff
        self.next_lift_off = self.lift_off + p.period
        self.swing_start = self.lift_off.copy()  # the current swing segment's start
        self.swing_end = self.lift_off + t_swing
        self.start_point = np.stack([np.full(4, p.foot_x - 0.5 * p.step_length),
                                     np.full(4, -p.stance_depth + p.touchdown_offset)], -1)
        self.extra_clearance = np.zeros(4)
        self.reflexes = np.zeros(4, np.int64)
        # Stance anchor: (x, z) at time t where a touchdown was found; NaN = not yet, the
        # stance then follows the planned touchdown point (and searches below it).
        self.anchor = np.full((4, 2), np.nan)
        self.anchor_time = np.full(4, np.nan)
        self.search_start = np.full(4, np.nan)  # an anchored stance that lost contact
        # Whether the swinging foot has been free of contact since liftoff: a swing starts
        # with the foot still on the ground, unloading; only later contacts are events.
        self.airborne = np.zeros(4, bool)
        self.confirmed = np.ones(4, bool)  # the touchdown's contact seen again
        self._last_foot = self.start_point.copy()  # the foot targets of the last tick
        self.counts = EventCounts.zeros()
        # The last touchdown found per leg: its height in the level frame (pitch-corrected
        # hip frame) + the nominal stance depth (0 = flat ground at the nominal body
        # height), m, and when, s.
        self.touchdown_height = np.zeros(4)
        self.touchdown_time = np.full(4, self.time)

    def take_counts(self) -> EventCounts:
        """The event counts since the last call, and restart them."""
        counts, self.counts = self.counts, EventCounts.zeros()
        return counts

    def phase(self) -> float:
        """Current cycle phase of FL in [0, 1) (the clock's)."""
        return float(np.mod(self.time / self.params.period, 1.0))

    def stand(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (4, 2) rad of the nominal stance at mid-stance, and zero rates."""
        return nominal_stance(self.params, self.geometry)

    # --------------------------------------------------------------- targets

    def advance(self, swing_params: np.ndarray, reflex_params: np.ndarray,
                n_ticks: int) -> EventBlock:
        """``plan`` the next ``n_ticks`` ticks and ``commit`` them all."""
        block = self.plan(swing_params, reflex_params, n_ticks)
        self.commit(block, n_ticks)
        return block

    def plan(self, swing_params: np.ndarray, reflex_params: np.ndarray,
             n_ticks: int) -> EventBlock:
        """Targets for the next ``n_ticks`` ticks as things stand (no event changes them),
        the swing parameters relaxing towards ``swing_params`` (4, 3) m as in the trot;
        ``reflex_params`` (4, 4) apply to events from now on (``action_to_reflex_params``).
        Changes nothing but the reflex parameters until ``commit``."""
        p, r = self.params, self.reflex
        self.reflex_params = np.asarray(reflex_params, dtype=float)
        out = np.empty((gait_kernels.TROT_ROWS, n_ticks, 4, 2))
        swing, new_cycle = np.empty((n_ticks, 4), bool), np.empty((n_ticks, 4), bool)
        fraction, times = np.empty((n_ticks, 4)), np.empty(n_ticks)
        blended, start = np.empty((n_ticks, 4, 3)), np.empty((n_ticks, 4, 2))
        worst = gait_kernels.event_plan_block(
            self.tick, self.dt, n_ticks, self._decay, self.swing_params,
            np.ascontiguousarray(swing_params, dtype=float), p.period, p.swing_fraction,
            p.stance_depth, p.foot_x, r.settle_time, r.search_depth, r.search_speed,
            self.events, MAX_REACH, self.geometry.link1, self.geometry.link2, self.anchor,
            self.anchor_time, self.search_start, self.lift_off, self.next_lift_off,
            self.swing_start, self.swing_end, self.start_point, self.extra_clearance, out,
            swing, fraction, times, blended, new_cycle, start)
        if worst >= 0.0:
            raise out_of_reach(worst, self.geometry)
        return EventBlock(q_des=out[gait_kernels.T_Q], dq_des=out[gait_kernels.T_DQ],
                          foot=out[gait_kernels.T_FOOT], swing=swing, swing_fraction=fraction,
                          times=times, _blended=blended, _new_cycle=new_cycle, _start=start)

    def plan_reference(self, swing_params: np.ndarray, reflex_params: np.ndarray,
                       n_ticks: int) -> EventBlock:
        """``plan`` in numpy array operations: the rules as written down, the reference the
        compiled path (``gait_kernels.event_plan_block``) is tested against."""
        p, r = self.params, self.reflex
        self.reflex_params = np.asarray(reflex_params, dtype=float)
        k = np.arange(1, n_ticks + 1)
        times = (self.tick + k) * self.dt  # on the tick grid: no drift over an episode
        decay = self._decay ** k[:, None, None]
        blended = swing_params + (self.swing_params - swing_params) * decay  # (ticks, 4, 3)
        clearance, length, offset = np.moveaxis(blended, -1, 0)
        t_swing = p.swing_fraction * p.period
        t = times[:, None]
        eps = 0.5 * self.dt  # boundaries compared half a tick early: free of rounding
        a_x = p.foot_x - 0.5 * length  # stance end / swing start x, (ticks, 4)
        b = np.stack([p.foot_x + 0.5 * length, -p.stance_depth + offset], -1)  # planned B
        # This cycle's stance: from the anchor (or the planned B at the swing's end) to A.
        anchored = ~np.isnan(self.anchor_time)
        x0 = np.where(anchored, self.anchor[:, 0], b[..., 0])
        z0 = np.where(anchored, self.anchor[:, 1], b[..., 1])
        t0 = np.where(anchored, self.anchor_time, self.swing_end)
        span = np.maximum(self.next_lift_off - t0, self.dt)
        sigma = np.clip((t - t0) / span, 0.0, 1.0)
        st_x = x0 + (a_x - x0) * sigma
        st_vx = np.where((t >= t0 - eps) & (t < self.next_lift_off - eps), (a_x - x0) / span,
                         0.0)
        st_z, st_vz = z0, np.zeros_like(z0)
        if self.events:
            # An anchored stance returns from the contact height to the planned touchdown
            # height over settle_time: the body re-levels on the stance feet (stopping at
            # contact alone would let it sink or tilt a little more at every early contact).
            ramp = np.clip((t - t0) / r.settle_time, 0.0, 1.0)
            st_z = np.where(anchored, z0 + (b[..., 1] - z0) * ramp, z0)
            st_vz = np.where(anchored & (ramp > 0) & (ramp < 1),
                             (b[..., 1] - z0) / r.settle_time, 0.0)
            # Search below the planned touchdown (a late one), or below a lost anchor.
            searching = ~anchored | ~np.isnan(self.search_start)
            since = t - np.where(anchored, self.search_start, self.swing_end)
            floor = np.minimum(b[..., 1] - r.search_depth, st_z)
            drop = np.where(searching & (since > 0), r.search_speed * since, 0.0)
            st_z = np.maximum(st_z - drop, floor)
            st_vz = np.where(searching & (since > 0) & (st_z > floor), st_vz - r.search_speed,
                             st_vz)
        # The swing in flight, and the next cycle's swing where the clock starts one.
        new_cycle = t >= self.next_lift_off - eps
        stance_end = np.stack([a_x, st_z], -1)
        seg_start = np.where(new_cycle, self.next_lift_off, self.swing_start)
        seg_end = np.where(new_cycle, self.next_lift_off + t_swing, self.swing_end)
        start = np.where(new_cycle[..., None], self._stance_end_at_liftoff(stance_end, times),
                         self.start_point)
        extra = np.where(new_cycle, 0.0, self.extra_clearance)
        duration = np.maximum(seg_end - seg_start, self.dt)
        s, ds, dds = minimum_jerk_phase(t - seg_start, duration)
        pos_sw, vel_sw, acc_sw = bezier_swing(start, b, clearance + extra, s[..., None],
                                              ds[..., None], dds[..., None])
        in_swing = new_cycle | (t < self.swing_end - eps)
        stance_pos = np.stack([st_x, st_z], -1)
        stance_vel = np.stack([st_vx, st_vz], -1)
        foot = np.where(in_swing[..., None], pos_sw, stance_pos)
        vel = np.where(in_swing[..., None], vel_sw, stance_vel)
        acc = np.where(in_swing[..., None], acc_sw, 0.0)
        foot, vel, acc = self._within_reach(foot, vel, acc)
        q_des, dq_des, _ = joint_targets_reference(foot, vel, acc, self.geometry)
        lift_off = np.where(new_cycle, self.next_lift_off, self.lift_off)
        fraction = np.where(in_swing, (t - lift_off) / t_swing, 1.0)
        return EventBlock(q_des=q_des, dq_des=dq_des, foot=foot, swing=in_swing,
                          swing_fraction=fraction, times=times, _blended=blended,
                          _new_cycle=new_cycle, _start=start)

    def commit(self, block: EventBlock, end: int, begin: int = 0) -> None:
        """Advance the clock over ticks [begin, end) of ``block``, a ``plan`` made from the
        state as it was before its tick ``begin`` (the ticks before were committed already),
        and roll over the legs whose next cycle started in them."""
        if not 0 <= begin < end <= block.times.shape[0]:
            raise ValueError(f"commit ticks 0 <= begin < end <= {block.times.shape[0]} of "
                             f"this plan, got [{begin}, {end})")
        i = end - 1
        t_swing = self.params.swing_fraction * self.params.period
        rolled = block._new_cycle[i].copy()
        if begin:  # rolled over in an earlier commit of this plan already
            rolled &= ~block._new_cycle[begin - 1]
        if rolled.any():
            self.start_point[rolled] = block._start[i][rolled]
            self.lift_off[rolled] = self.next_lift_off[rolled]
            self.next_lift_off[rolled] += self.params.period
            self.swing_start[rolled] = self.lift_off[rolled]
            self.swing_end[rolled] = self.lift_off[rolled] + t_swing
            self.extra_clearance[rolled] = 0.0
            self.reflexes[rolled] = 0
            self.anchor[rolled] = np.nan
            self.anchor_time[rolled] = np.nan
            self.search_start[rolled] = np.nan
            self.airborne[rolled] = False
        self.tick += end - begin
        self.time = float(block.times[i])
        self.swing_params = block._blended[i]
        self._last_foot = block.foot[i]

    def _within_reach(self, foot, vel, acc):
        """Targets beyond ``MAX_REACH`` of the leg's length (a deep search under a low
        touchdown offset, a reflex start behind a stretched leg) pulled in to it, at rest:
        a stretched leg is singular (no joint rates for a foot velocity)."""
        radius = np.hypot(foot[..., 0], foot[..., 1])
        limit = MAX_REACH * (self.geometry.link1 + self.geometry.link2)
        out = radius > limit
        if not out.any():
            return foot, vel, acc
        scale = np.where(out, limit / np.maximum(radius, 1e-9), 1.0)[..., None]
        return (foot * scale, np.where(out[..., None], 0.0, vel),
                np.where(out[..., None], 0.0, acc))

    def _stance_end_at_liftoff(self, stance_end: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The stance's end point at each leg's liftoff tick, broadcast over the block: the
        first tick at or after ``next_lift_off`` (the new swing starts where stance ended)."""
        index = np.argmax(times[:, None] >= self.next_lift_off - 0.5 * self.dt, axis=0)  # (4,)
        at = np.maximum(index - 1, 0)  # the last stance tick before it
        return stance_end[at, np.arange(4)][None]

    # --------------------------------------------------------------- events

    def observe(self, block: EventBlock, force: np.ndarray, q_reading: np.ndarray,
                pitch: float = 0.0, foot_offset: np.ndarray | None = None) -> bool:
        """Apply a committed sub-block's contact events; True if any changed the plan.

        ``force``: the channel's force magnitude per tick and leg (ticks, 4) N;
        ``q_reading``: the joint readings at its last tick (4, 2) rad (the foot's position by
        kinematics); ``pitch``: the body pitch reading there, rad (for the touchdown height);
        ``foot_offset``: (4,) m the targets were moved by along z after planning
        (``quadenv.leveling``), taken off the measured foot where the plan uses it.
        No-op without events. Per leg:

        * in swing, once airborne (a tick without contact since liftoff): the first contact
          is a touchdown at or after ``collision_fraction`` of the swing, else a collision;
        * in stance without a touchdown yet (the swing ended in the air): contact is a late
          touchdown;
        * in stance within ``confirm_time`` of a touchdown: no contact on any tick of the
          sub-block unconfirms it (a false alarm in the air, a slip), and the foot searches
          below; a later contact anchors it again.
        """
        if not self.events:
            return False
        r, now = self.reflex, self.time
        contact = np.asarray(force) >= self.reflex_params[:, 3]
        hit_any = contact.any(axis=0).tolist()
        swing_now = block.swing[-1].tolist()
        geometry = self.geometry
        # Per-leg state as Python values (numpy scalars cost ~1 us an operation; a leg's
        # iteration changes only its own entries, read before it does).
        airborne, confirmed = self.airborne.tolist(), self.confirmed.tolist()
        anchored_legs = (~np.isnan(self.anchor_time)).tolist()
        searching_legs = (~np.isnan(self.search_start)).tolist()

        def measured(leg: int) -> tuple[np.ndarray, float]:
            """The leg's foot by kinematics (hip frame, in the plan's frame: less the
            leg's ``foot_offset``) and the real foot's height in the level frame (world
            vertical under ``pitch``, nose down positive)."""
            foot = forward_kinematics(q_reading[leg], geometry)
            level_z = float(-foot[0] * np.sin(pitch) + foot[1] * np.cos(pitch))
            if foot_offset is not None:
                foot = foot - np.array([0.0, foot_offset[leg]])
            return foot, level_z

        changed = False
        for leg in range(4):
            if swing_now[leg]:
                if not hit_any[leg]:  # the swing's last tick is free: airborne (if not yet)
                    self.airborne[leg] = True
                    continue
                hits = contact[:, leg]
                swinging = block.swing[:, leg]
                if not airborne[leg]:
                    free = swinging & ~hits
                    if not free.any():
                        continue
                    self.airborne[leg] = True
                    swinging = swinging & (np.arange(hits.size) > np.argmax(free))
                swing_hits = hits & swinging
                if not swing_hits.any():
                    continue
                first = int(np.argmax(swing_hits))
                if block.swing_fraction[first, leg] >= r.collision_fraction:
                    planned = self.swing_params[leg, 2] - self.params.stance_depth
                    if self._last_foot[leg, 1] - planned > r.early_margin:
                        self._touch_down(leg, *measured(leg), now)
                        self.swing_end[leg] = now
                        self.counts.early_touchdown[leg] += 1
                        changed = True
                    else:  # ground where planned: the swing ends as planned
                        self._note_touchdown(leg, now, measured(leg)[1])
                elif self.reflexes[leg] < r.max_reflexes:
                    self._reflex(leg, measured(leg)[0], now)
                    self.counts.collision[leg] += 1
                    changed = True
                continue
            anchored, searching = anchored_legs[leg], searching_legs[leg]
            if hit_any[leg] and (not anchored or searching):
                if not anchored:
                    self.counts.late_touchdown[leg] += 1
                self._touch_down(leg, *measured(leg), now)
                changed = True
            elif anchored and not searching and not confirmed[leg]:
                if hit_any[leg]:
                    self.confirmed[leg] = True
                elif now - self.anchor_time[leg] >= r.confirm_time:
                    self.search_start[leg] = now
                    self.counts.lost_contact[leg] += 1
                    changed = True
        return changed

    def _touch_down(self, leg: int, foot: np.ndarray, level_z: float, now: float) -> None:
        """Stance from here, anchored ``press_depth`` below the foot target of this tick:
        the target, not the measured foot, keeps the PD's preload that carries the body
        (the measured foot sits above the target by the leg's sag). ``foot``, ``level_z``:
        the measured foot (hip frame) and its level-frame height, for the touchdown
        height."""
        target = self._last_foot[leg]
        self.anchor[leg] = (target[0], min(target[1], foot[1]) - self.reflex.press_depth)
        self.anchor_time[leg] = now
        self.search_start[leg] = np.nan
        self.confirmed[leg] = False
        self._note_touchdown(leg, now, level_z)

    def _note_touchdown(self, leg: int, now: float, level_z: float) -> None:
        """Record a touchdown for the contact features."""
        self.touchdown_height[leg] = level_z + self.params.stance_depth
        self.touchdown_time[leg] = now

    def _reflex(self, leg: int, foot: np.ndarray, now: float) -> None:
        r = self.reflex
        lift, retraction, extension, _ = self.reflex_params[leg]
        latest = self.next_lift_off[leg] - r.min_stance
        self.swing_start[leg] = now
        self.swing_end[leg] = max(min(self.swing_end[leg] + extension, latest),
                                  now + 2 * self.dt)
        # The target steps back at once (the PD pulls the foot off what it hit); the swing
        # goes on from there, its apex ``lift`` higher.
        self.start_point[leg] = (foot[0] - retraction, foot[1])
        self.extra_clearance[leg] = lift
        self.reflexes[leg] += 1

