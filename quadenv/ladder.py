"""The terrain ladder: levels 0..14 of one course kind, from flat to beyond what any
controller here crosses, after legged_gym's terrain levels (issue 33).

Every level's parameters are one row of ``LADDER`` (heights in m); level 6 is today's
difficulty 1 (``quadenv.terrain.TerrainParams``' heights), and the heights grow by a sixth
of those per level, to 2.33x at level 14, where the bars stand up to 0.23 m, above the
swing's highest clearance (0.16 m, ``quadenv.trot``) plus the event gait's largest reflex
lift. The kinds:

* ``steps``: slabs up and down (``quadenv.terrain``'s steps: each rise drawn from the
  level's ``step_rise``, tops kept below ``max_step_height``);
* ``bars``: bars across the path (``quadenv.terrain``'s obstacles) of the level's
  ``bar_height``;
* ``mixed``: bars on slabs;
* ``stairs``: flights of ``stair_steps`` steps of ``stair_rise`` up, a landing, and as
  many down, treads of ``STAIR_TREAD`` (longer than the body, 0.44 m hip to hip, so each
  pair of legs takes one step at a time: fair to a body without abduction);
* ``gaps``: a platform ``gap_depth`` high, from behind the spawn point to the run-out, cut
  by trenches across the path of ``gap_width``, ``GAP_SPACING`` apart: a foot that steps
  over one finds no ground where the gait planned it, and from level 5 none within its
  reach (0.125 m deep; a leg of 0.5 m reaches 0.10 m below its 0.40 m stance). Across the
  whole width, so no sideways foot placement is needed (fair to a body without abduction).

A course is pure: ``ladder_course(kind, level, rng)`` draws it from ``rng`` alone.

The adaptive curriculum (``next_level``) follows legged_gym: after an episode that crossed
the course the env's level rises by one, after a fall it drops by one (never below 0 or
above the top), and otherwise it stays. The metric (``level_reached``, in
``studies.stats``) is the highest level whose success on unseen courses is at least 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from quadenv.terrain import Box, Course, TerrainParams, generate_course

LADDER_KINDS: tuple[str, ...] = ("steps", "bars", "mixed", "stairs", "gaps")
REFERENCE_LEVEL = 6  # today's difficulty 1
STAIR_TREAD = 0.5  # m: longer than the body (0.44 m hip to hip)
GAP_SPACING = (0.6, 1.2)  # m: platform between trenches, about the bars' spacing
PLATFORM_BEHIND = 1.0  # m: the gaps' platform starts this far behind the spawn point


@dataclass(frozen=True)
class Level:
    """One rung of the ladder; heights in m (``scale`` times today's difficulty 1).

    Attributes:
        level: its index, 0 (flat) .. ``len(LADDER) - 1``.
        scale: heights relative to today's difficulty 1 (``REFERENCE_LEVEL``).
        step_rise: (min, max) height change between consecutive slabs.
        max_step_height: highest slab top above the ground.
        bar_height: (min, max) bar height above the surface it stands on.
        stair_rise: the height of each stair.
        stair_steps: stairs per flight.
        gap_width: (min, max) trench width along x.
        gap_depth: the trenches' depth (the platform's height).
    """

    level: int
    scale: float
    step_rise: tuple[float, float]
    max_step_height: float
    bar_height: tuple[float, float]
    stair_rise: float
    stair_steps: int
    gap_width: tuple[float, float] = (0.0, 0.0)
    gap_depth: float = 0.0


# The ladder, one row per level: today's difficulty-1 heights (steps rise 0.03-0.08 m, tops
# up to 0.16 m; bars 0.04-0.10 m) times level / 6; stairs of 0.02 m more a level from
# level 1 (0.12 m at level 6) in flights of 3; trenches 0.01-0.02 m wider a level (0.06-0.12
# m at level 6, up to about the trot's step) and 0.025 m deeper, to 0.25 m from level 10.
LADDER: tuple[Level, ...] = tuple(
    Level(level=k, scale=k / REFERENCE_LEVEL,
          step_rise=(round(0.03 * k / 6, 4), round(0.08 * k / 6, 4)),
          max_step_height=round(0.16 * k / 6, 4),
          bar_height=(round(0.04 * k / 6, 4), round(0.10 * k / 6, 4)),
          stair_rise=round(0.02 * k, 4), stair_steps=3,
          gap_width=(round(0.01 * k, 4), round(0.02 * k, 4)),
          gap_depth=round(min(0.025 * k, 0.25), 4))
    for k in range(15))
TOP_LEVEL = len(LADDER) - 1


def check_level(level: int) -> int:
    """``level`` as an int, or ``ValueError`` listing the ladder's levels."""
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or \
            not 0 <= int(level) <= TOP_LEVEL:
        raise ValueError(f"a terrain level is an integer in 0..{TOP_LEVEL} (the ladder's "
                         f"{len(LADDER)} levels, quadenv.ladder.LADDER), got {level!r}")
    return int(level)


def check_kind(kind: str) -> str:
    if kind not in LADDER_KINDS:
        raise ValueError(f"a ladder's terrain kind is one of {LADDER_KINDS}, got {kind!r}")
    return kind


def level_terrain_params(level: int, base: TerrainParams = TerrainParams()) -> TerrainParams:
    """``quadenv.terrain.TerrainParams`` with the heights of ``level`` (the course layout,
    lengths and spacing, from ``base``), to generate at difficulty 1."""
    row = LADDER[check_level(level)]
    return replace(base, step_rise=row.step_rise, max_step_height=row.max_step_height,
                   obstacle_height=row.bar_height)


def ladder_course(kind: str, level: int, rng: np.random.Generator,
                  base: TerrainParams = TerrainParams()) -> Course:
    """A course of ``kind`` at ``level``, drawn from ``rng`` (pure: the same generator state
    gives the same course). Its ``difficulty`` records the level's ``scale``."""
    check_kind(kind)
    row = LADDER[check_level(level)]
    if row.level == 0:
        course = generate_course("flat", 0.0, rng, base)
    elif kind == "stairs":
        course = _stairs(row, rng, base)
    elif kind == "gaps":
        course = _gaps(row, rng, base)
    else:
        terrain = {"bars": "obstacles"}.get(kind, kind)
        course = generate_course(terrain, 1.0, rng, level_terrain_params(row.level, base))
    return replace(course, kind=kind, difficulty=row.scale)


def _stairs(row: Level, rng: np.random.Generator, p: TerrainParams) -> Course:
    """Flights up and down: ``stair_steps`` stairs of ``stair_rise`` up, a landing of
    1-2 treads, as many down, then flat ground for 0.5-1.5 m, repeated to the run-out."""
    boxes, x, end = [], p.start_pad + rng.uniform(0.0, 0.5), p.length + p.run_out
    n = row.stair_steps
    while x < end:
        heights = [row.stair_rise * (i + 1) for i in range(n)]
        landing = int(rng.integers(1, 3))
        profile = heights + [heights[-1]] * landing + heights[::-1][1:]
        for height in profile:
            x1 = min(x + STAIR_TREAD, end)
            boxes.append(Box(x, x1, 0.0, height, "step"))
            x = x1
            if x >= end:
                break
        x += rng.uniform(0.5, 1.5)
    return Course(kind="stairs", difficulty=row.scale, boxes=tuple(boxes),
                  finish_x=p.length, width=p.width)


def _gaps(row: Level, rng: np.random.Generator, p: TerrainParams) -> Course:
    """A platform ``gap_depth`` high from ``PLATFORM_BEHIND`` behind the spawn point to the
    run-out, cut by trenches of ``gap_width`` down to the ground, the first 0-0.5 m after
    the run-up, then every ``GAP_SPACING``."""
    boxes, start, end = [], -PLATFORM_BEHIND, p.length + p.run_out
    gap = p.start_pad + rng.uniform(0.0, 0.5)
    while gap < p.length:
        boxes.append(Box(start, gap, 0.0, row.gap_depth, "step"))
        start = gap + rng.uniform(*row.gap_width)
        gap = start + rng.uniform(*GAP_SPACING)
    boxes.append(Box(start, end, 0.0, row.gap_depth, "step"))
    return Course(kind="gaps", difficulty=row.scale, boxes=tuple(boxes),
                  finish_x=p.length, width=p.width)


def next_level(level: int, crossed: bool, fell: bool) -> int:
    """The curriculum's level after an episode: up one on a crossed course, down one on a
    fall, else the same; within 0..``TOP_LEVEL``."""
    level = check_level(level)
    if crossed and not fell:
        return min(level + 1, TOP_LEVEL)
    if fell:
        return max(level - 1, 0)
    return level


def ladder_table() -> str:
    """``LADDER`` as a markdown table (the docs' page and the reports' header)."""
    lines = ["| level | × today's heights | step rise (m) | highest slab (m) | bar height (m) "
             "| stair rise (m) | gap width (m) | gap depth (m) |",
             "|---|---|---|---|---|---|---|---|"]
    for row in LADDER:
        lines.append(f"| {row.level} | {row.scale:.2f} | {row.step_rise[0]:.3f}–"
                     f"{row.step_rise[1]:.3f} | {row.max_step_height:.3f} | "
                     f"{row.bar_height[0]:.3f}–{row.bar_height[1]:.3f} | "
                     f"{row.stair_rise:.2f} × {row.stair_steps} | "
                     f"{row.gap_width[0]:.2f}–{row.gap_width[1]:.2f} | {row.gap_depth:.3f} |")
    return "\n".join(lines)
