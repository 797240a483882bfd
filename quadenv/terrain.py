"""Seeded courses of steps and obstacles along +x, as static boxes in a scene.

The robot spawns at x = 0 on flat ground; features start after a flat run-up
(``TerrainParams.start_pad``) and the course ends at ``TerrainParams.length`` (the finish
line). Kinds:

* ``flat``: nothing but the ground plane;
* ``steps``: slabs across the path, each ``step_length`` long, whose top rises or falls by a
  random ``step_rise`` from the previous one (never below the ground, at most
  ``max_step_height``);
* ``obstacles``: bars across the path, ``obstacle_depth`` long in x, ``obstacle_height``
  high, spaced by ``obstacle_gap``; the nominal swing's clearance is lower than most, so a
  swing foot hits them unless the policy lifts it;
* ``mixed``: steps with bars standing on the slabs (spaced twice as far).

All heights scale with ``difficulty`` in [0, 1] (0 = flat everywhere), for curricula. The
generation is pure (a ``Course`` from a generator); ``build_course`` puts it into a scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from quadenv.bullet import pybullet
from quadenv.robot import Scene

TerrainKind = Literal["flat", "steps", "obstacles", "mixed"]
TERRAIN_KINDS: tuple[str, ...] = ("flat", "steps", "obstacles", "mixed")
STEP_COLOR = (0.55, 0.55, 0.6, 1.0)
OBSTACLE_COLOR = (0.8, 0.35, 0.2, 1.0)


@dataclass(frozen=True)
class TerrainParams:
    """Course layout; lengths and heights in m, heights at ``difficulty`` 1.

    Attributes:
        length: x of the finish line, m.
        start_pad: flat run-up from x = 0 before the first feature, m.
        run_out: flat continuation after the finish line (at the last slab's height), m.
        width: extent across the path (y), m.
        step_length: (min, max) slab length along x, m.
        step_rise: (min, max) |height change| between consecutive slabs, m.
        max_step_height: highest slab top above the ground, m.
        obstacle_height: (min, max) bar height above the surface it stands on, m.
        obstacle_depth: (min, max) bar extent along x, m.
        obstacle_gap: (min, max) distance between consecutive bars, m.
        edge_margin: bars keep this far from slab edges, m.
    """

    length: float = 6.0
    start_pad: float = 1.0
    run_out: float = 3.0
    width: float = 1.2
    step_length: tuple[float, float] = (0.5, 1.0)
    step_rise: tuple[float, float] = (0.03, 0.08)
    max_step_height: float = 0.16
    obstacle_height: tuple[float, float] = (0.04, 0.10)
    obstacle_depth: tuple[float, float] = (0.03, 0.08)
    obstacle_gap: tuple[float, float] = (0.6, 1.2)
    edge_margin: float = 0.12

    def __post_init__(self) -> None:
        if not (self.length > self.start_pad >= 0.5 and self.run_out >= 0 and self.width > 0):
            raise ValueError("TerrainParams needs length > start_pad >= 0.5 m (the robot "
                             "spawns on the run-up), run_out >= 0 and width > 0")
        for name in ("step_length", "step_rise", "obstacle_height", "obstacle_depth",
                     "obstacle_gap"):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise ValueError(f"TerrainParams.{name} must be (min, max) with 0 <= min <= "
                                 f"max, got {(low, high)}")


@dataclass(frozen=True)
class Box:
    """A static box: x range [x0, x1] m, from z = ``base`` up to ``top`` m, full width."""

    x0: float
    x1: float
    base: float
    top: float
    kind: Literal["step", "obstacle"]


@dataclass(frozen=True)
class Course:
    """A generated course: its boxes and the finish line x (m)."""

    kind: str
    difficulty: float
    boxes: tuple[Box, ...]
    finish_x: float
    width: float

    def height_at(self, x: float | np.ndarray) -> np.ndarray:
        """Surface height (m) of the course at ``x`` (m): the highest box top there, or 0.

        One vectorised comparison against every box (a 50 m course has ~150): a loop over
        the boxes cost 0.3 ms per call."""
        x = np.asarray(x, dtype=float)
        if not self.boxes:
            return np.zeros_like(x)
        x0, x1, top = self._box_arrays
        inside = (x[..., None] >= x0) & (x[..., None] <= x1)
        return np.max(np.where(inside, top, 0.0), axis=-1, initial=0.0)

    @cached_property
    def _box_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x0, x1, top), each (boxes,) m."""
        return tuple(np.array([getattr(b, name) for b in self.boxes], dtype=float)
                     for name in ("x0", "x1", "top"))


def generate_course(
    kind: TerrainKind,
    difficulty: float,
    rng: np.random.Generator,
    params: TerrainParams = TerrainParams(),
) -> Course:
    """A random course of ``kind`` at ``difficulty`` in [0, 1], drawn from ``rng``."""
    if kind not in TERRAIN_KINDS:
        raise ValueError(f"terrain must be one of {TERRAIN_KINDS}, got {kind!r}")
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
    boxes: list[Box] = []
    slabs = _slabs(rng, difficulty, params) if kind in ("steps", "mixed") else []
    boxes += slabs
    if kind in ("obstacles", "mixed"):
        spacing = 2.0 if kind == "mixed" else 1.0
        boxes += _bars(rng, difficulty, params, slabs, spacing)
    return Course(kind=kind, difficulty=difficulty, boxes=tuple(boxes),
                  finish_x=params.length, width=params.width)


def _slabs(rng: np.random.Generator, difficulty: float, p: TerrainParams) -> list[Box]:
    slabs, x, height = [], p.start_pad, 0.0
    end = p.length + p.run_out
    while x < end:
        length = rng.uniform(*p.step_length)
        rise = difficulty * rng.uniform(*p.step_rise)
        # Go down when up would leave the allowed band, else either way at random.
        up = height + rise <= difficulty * p.max_step_height and (height - rise < 0
                                                                  or rng.random() < 0.5)
        height = height + rise if up else max(height - rise, 0.0)
        x1 = end if x + length > p.length else x + length  # the last slab runs out
        if height > 0:
            slabs.append(Box(x, x1, 0.0, height, "step"))
        x = x1
    return slabs


def _bars(rng: np.random.Generator, difficulty: float, p: TerrainParams,
          slabs: list[Box], spacing: float) -> list[Box]:
    bars, x = [], p.start_pad + rng.uniform(0.0, p.obstacle_gap[0])
    edges = [e for s in slabs for e in (s.x0, s.x1)]
    while x < p.length:
        depth = rng.uniform(*p.obstacle_depth)
        x0, x1 = x, x + depth
        if any(x0 - p.edge_margin < e < x1 + p.edge_margin for e in edges):
            x += p.edge_margin  # too close to a slab edge: slide along and try again
            continue
        base = max((s.top for s in slabs if s.x0 <= x0 and x1 <= s.x1), default=0.0)
        bars.append(Box(x0, x1, base, base + difficulty * rng.uniform(*p.obstacle_height),
                        "obstacle"))
        x = x1 + spacing * rng.uniform(*p.obstacle_gap)
    return [b for b in bars if b.top > b.base]


# pybullet 3.2.7's shape arrays hold at most 16 shapes: collision arrays drop the rest
# silently, visual arrays crash. Bodies are built in parts of this many boxes.
MAX_SHAPE_ARRAY = 16


def build_course(scene: Scene, course: Course, friction: float = 0.8,
                 visual: bool = True) -> list[int]:
    """Add the course to ``scene`` as static bodies of up to 16 boxes each (compound
    shapes: PyBullet's step cost grows with the body count, ~0.4 us per body per step).

    With ``visual`` the boxes are also coloured for rendering. Returns the body ids.
    """
    c = scene.client
    centers, halves, colors = [], [], []
    for box in course.boxes:
        centers.append([0.5 * (box.x0 + box.x1), 0.0, 0.5 * (box.base + box.top)])
        halves.append([0.5 * (box.x1 - box.x0), 0.5 * course.width, 0.5 * (box.top - box.base)])
        colors.append(STEP_COLOR if box.kind == "step" else OBSTACLE_COLOR)
    bodies = []
    for start in range(0, len(centers), MAX_SHAPE_ARRAY):
        part = slice(start, start + MAX_SHAPE_ARRAY)
        kinds = [pybullet.GEOM_BOX] * len(centers[part])
        shape = c.createCollisionShapeArray(kinds, halfExtents=halves[part],
                                            collisionFramePositions=centers[part])
        look = -1
        if visual:
            look = c.createVisualShapeArray(kinds, halfExtents=halves[part],
                                            visualFramePositions=centers[part],
                                            rgbaColors=colors[part])
        body = c.createMultiBody(0.0, shape, look, [0.0, 0.0, 0.0])
        c.changeDynamics(body, -1, lateralFriction=friction)
        bodies.append(body)
    return bodies
