"""Course generation (pure) and its boxes in PyBullet."""

from __future__ import annotations

import numpy as np
import pytest

from quadenv.robot import Scene
from quadenv.terrain import TERRAIN_KINDS, TerrainParams, build_course, generate_course

P = TerrainParams()


@pytest.mark.parametrize("kind", TERRAIN_KINDS)
def test_spawn_area_is_always_clear(kind) -> None:
    for seed in range(200):
        course = generate_course(kind, 1.0, np.random.default_rng(seed))
        assert all(box.x0 >= P.start_pad for box in course.boxes)
        assert not course.height_at(np.linspace(-0.6, P.start_pad, 200)[:-1]).any()


def test_same_seed_same_course_other_seed_other_course() -> None:
    a = generate_course("mixed", 1.0, np.random.default_rng(5))
    b = generate_course("mixed", 1.0, np.random.default_rng(5))
    c = generate_course("mixed", 1.0, np.random.default_rng(6))
    assert a == b and a != c


def test_steps_rise_within_range_and_stay_in_the_band() -> None:
    for seed in range(100):
        course = generate_course("steps", 1.0, np.random.default_rng(seed))
        assert course.boxes, "a difficulty-1 step course has slabs"
        x = np.linspace(P.start_pad - 0.1, P.length, 4000)
        height = course.height_at(x)
        assert height.min() >= 0.0 and height.max() <= P.max_step_height + 1e-12
        jumps = np.abs(np.diff(height))
        jumps = jumps[jumps > 1e-9]
        assert np.all((jumps >= P.step_rise[0] - 1e-9) & (jumps <= P.step_rise[1] + 1e-9))
        # The course is covered up to its end (the last slab runs out past the finish).
        assert course.boxes[-1].x1 >= P.length or height[-1] == 0.0


def test_bars_have_their_heights_and_keep_off_slab_edges() -> None:
    for seed in range(100):
        course = generate_course("mixed", 1.0, np.random.default_rng(seed))
        slabs = [b for b in course.boxes if b.kind == "step"]
        bars = [b for b in course.boxes if b.kind == "obstacle"]
        edges = np.array([e for s in slabs for e in (s.x0, s.x1)])
        for bar in bars:
            assert P.obstacle_height[0] - 1e-12 <= bar.top - bar.base <= P.obstacle_height[1]
            assert P.obstacle_depth[0] <= bar.x1 - bar.x0 <= P.obstacle_depth[1]
            assert np.all((edges < bar.x0 - P.edge_margin) | (edges > bar.x1 + P.edge_margin))
            assert bar.base == pytest.approx(course.height_at(bar.x0 - 0.01))
    obstacles = generate_course("obstacles", 1.0, np.random.default_rng(0))
    assert len(obstacles.boxes) >= 3
    assert all(b.kind == "obstacle" and b.base == 0.0 for b in obstacles.boxes)


def test_difficulty_scales_heights() -> None:
    assert generate_course("mixed", 0.0, np.random.default_rng(1)).boxes == ()
    full = generate_course("obstacles", 1.0, np.random.default_rng(1))
    half = generate_course("obstacles", 0.5, np.random.default_rng(1))
    np.testing.assert_allclose([b.top for b in half.boxes], [0.5 * b.top for b in full.boxes])
    assert generate_course("flat", 1.0, np.random.default_rng(1)).boxes == ()


def test_bad_arguments_raise() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="terrain must be one of"):
        generate_course("stairs", 0.5, rng)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"difficulty must be in \[0, 1\]"):
        generate_course("steps", 1.5, rng)
    with pytest.raises(ValueError, match="step_rise"):
        TerrainParams(step_rise=(0.1, 0.05))


def test_built_boxes_match_the_course_surface() -> None:
    course = generate_course("mixed", 1.0, np.random.default_rng(3))
    with Scene() as scene:
        scene.add_ground()
        bodies = build_course(scene, course, visual=False)
        assert len(bodies) == 1 and scene.client.getNumBodies() == 2  # ground + course
        c = scene.client
        for x in np.linspace(0.5, P.length, 60):
            hit = c.rayTest([x, 0.0, 1.0], [x, 0.0, -0.5])[0]
            assert hit[3][2] == pytest.approx(float(course.height_at(x)), abs=1e-6)
        assert build_course(scene, generate_course("flat", 1.0, np.random.default_rng(0))) == []


def test_long_courses_collide_everywhere() -> None:
    """More boxes than one PyBullet shape array holds: built in parts, every box solid."""
    course = generate_course("mixed", 1.0, np.random.default_rng(0), TerrainParams(length=50.0))
    assert len(course.boxes) > 40
    with Scene() as scene:
        bodies = build_course(scene, course)
        assert len(bodies) == -(-len(course.boxes) // 16)
        for x in np.linspace(1.001, 50.0, 400):
            hit = scene.client.rayTest([x, 0.0, 1.0], [x, 0.0, -0.5])[0]
            surface = hit[3][2] if hit[0] >= 0 else 0.0
            # float32 shapes: ~3e-6 m of rounding at 50 m from the origin
            assert surface == pytest.approx(float(course.height_at(x)), abs=1e-5), x


@pytest.mark.parametrize("kind", ["flat", "steps", "obstacles", "mixed"])
def test_height_at_is_the_highest_box_top_under_x(kind: str) -> None:
    """The vectorised lookup against the definition, box by box, on a 50 m course."""
    course = generate_course(kind, 1.0, np.random.default_rng(3), TerrainParams(length=50.0))
    x = np.random.default_rng(4).uniform(-1.0, 55.0, 3000)
    expected = np.zeros_like(x)
    for box in course.boxes:
        expected = np.where((x >= box.x0) & (x <= box.x1), np.maximum(expected, box.top),
                            expected)
    np.testing.assert_array_equal(course.height_at(x), expected)
    assert course.height_at(2.5).shape == ()
