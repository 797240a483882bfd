"""Episode statistics: a real flat-ground episode and the summary arithmetic."""

from __future__ import annotations

import gymnasium as gym
import pytest

from agents.rollout import EpisodeStats, run_episode, summarise, zero_policy


def test_nominal_gait_crosses_a_short_flat_course() -> None:
    env = gym.make("quadenv:QuadImpactFlat-v0", course_length=1.5)
    stats = run_episode(env, zero_policy(env.action_space), seed=5)
    assert stats.success and stats.fall is None
    assert stats.distance > 1.4  # from where it stood after settling
    assert stats.time_to_cross == stats.time and 2.0 < stats.time < 6.0  # ~0.47 m/s
    assert 20.0 < stats.mean_impact < stats.peak_impact
    assert stats.episode_return > 0
    assert stats.contact_agreement > 0.9 and stats.contact_f1 > 0.9
    # Cost of transport: the joints' work per weight (the URDF's 10 kg) and distance; a
    # trotting legged robot of this size sits well within (0.05, 5).
    assert 0.05 < stats.cost_of_transport < 5.0
    assert env.unwrapped.robot.total_mass == pytest.approx(10.0)
    env.close()


def episode(**kw) -> EpisodeStats:
    base = dict(seed=0, episode_return=1.0, success=False, fall=None, distance=1.0, time=20.0,
                time_to_cross=None, mean_impact=50.0, peak_impact=100.0, contact_agreement=None,
                contact_f1=None)
    return EpisodeStats(**{**base, **kw})


def test_summary_rates_and_means() -> None:
    summary = summarise([episode(success=True, time_to_cross=10.0, distance=6.0),
                         episode(fall="tilt", distance=2.0),
                         episode(distance=1.0, peak_impact=400.0)])
    assert summary["episodes"] == 3
    assert summary["success_rate"] == pytest.approx(1 / 3)
    assert summary["fall_rate"] == pytest.approx(1 / 3)
    assert summary["distance_m"] == pytest.approx(3.0)
    assert summary["time_to_cross_s"] == 10.0  # over the successful episode only
    assert summary["peak_impact_n"] == pytest.approx(200.0)
    assert summary["contact_agreement"] is None
    with pytest.raises(ValueError, match="at least one"):
        summarise([])


SOURCE_FOLDERS = ("agents", "quadenv", "estimator", "estimator_lab", "studies", "benchmarks",
                  "examples", "docs")


def test_course_seed_bases_own_disjoint_blocks_and_have_one_home() -> None:
    """Validation, test, tuning and the scripted table draw from disjoint seed blocks, each
    base and the spawn context defined once (agents.rollout), imported everywhere else."""
    import ast
    from pathlib import Path

    from agents.rollout import SEED_BASES, SEED_BLOCK, SPAWN

    blocks = [range(base, base + SEED_BLOCK) for base in sorted(SEED_BASES.values())]
    for first, second in zip(blocks, blocks[1:], strict=False):
        assert first.stop <= second.start, (first, second)
    assert SPAWN.get_start_method() == "spawn"
    repo = Path(__file__).resolve().parents[1]
    home = repo / "agents" / "rollout.py"
    # The project's own code only (a checkout may hold venvs and build trees beside it).
    sources = [repo / "train_rl.py", *(path for folder in SOURCE_FOLDERS
                                       for path in (repo / folder).rglob("*.py"))]
    for path in sorted(sources):
        if path == home:
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Assign):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
                assert not [n for n in names if n.endswith("SEED_BASE")], (path, names)
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "get_context":
                raise AssertionError(f"{path.relative_to(repo)}: a start-method context of its "
                                     "own; import agents.rollout.SPAWN")
