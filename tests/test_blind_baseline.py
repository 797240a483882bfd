"""The blind constant-action search (issue 14's baseline)."""

from __future__ import annotations

import numpy as np

from agents.rollout import constant_action
from studies.blind_baseline import REFERENCE, grid, markdown, rank, search


def test_constant_action_sets_the_swing_of_every_leg_and_no_reflex():
    action = constant_action((0.5, -1.0, 0.3))
    assert action.shape == (28,)
    np.testing.assert_array_equal(action[:12].reshape(4, 3), np.tile([0.5, -1.0, 0.3], (4, 1)))
    assert not action[12:].any()


def test_constant_action_takes_another_envs_action_shape():
    action = constant_action((0.5, 0.0, 1.0), (12,))
    assert action.shape == (12,)
    np.testing.assert_array_equal(action.reshape(4, 3), np.tile([0.5, 0.0, 1.0], (4, 1)))


def test_rank_orders_by_success_then_distance():
    rows = [{"candidate": [0, 0, 0], "success": 1.0, "fall": 0.0, "distance": 5.0},
            {"candidate": [0, 0, 0], "success": 0.0, "fall": 1.0, "distance": 1.0},
            {"candidate": [1, 0, 0], "success": 0.5, "fall": 0.0, "distance": 4.0},
            {"candidate": [1, 0, 0], "success": 0.5, "fall": 0.5, "distance": 4.0},
            {"candidate": [0, 1, 0], "success": 0.5, "fall": 0.0, "distance": 2.0},
            {"candidate": [0, 1, 0], "success": 0.5, "fall": 0.0, "distance": 2.0}]
    ranked = rank(rows)
    assert [r["candidate"] for r in ranked] == [[1, 0, 0], [0, 0, 0], [0, 1, 0]]
    assert ranked[0]["falls"] == 0.25 and ranked[0]["episodes"] == 2


def test_grid_spans_every_combination():
    levels = {"clearance": (-1.0, 1.0), "step_length": (0.0,), "touchdown": (0.0, 0.5, 1.0)}
    cells = grid(levels)
    assert len(cells) == 6 and len(set(cells)) == 6 and (1.0, 0.0, 0.5) in cells


def test_a_tiny_search_runs_the_real_env_and_tests_its_pick():
    levels = {"clearance": (0.0,), "step_length": (-1.0, 0.0), "touchdown": (0.0,)}
    results = search(("flat",), levels, episodes=1, test_episodes=2, workers=1,
                     course_length=1.5)
    runs = results["validation_runs"]
    assert sorted(tuple(r["candidate"]) for r in runs) == [(0.0, -1.0, 0.0), (0.0, 0.0, 0.0)]
    top = results["validation_top"]["flat"]
    best = max(runs, key=lambda r: (r["success"], r["distance"]))
    assert top[0]["candidate"] == best["candidate"] and top[0]["distance"] == best["distance"]
    test = results["test"]["flat"]
    assert set(test) == {"best blind constant", "nominal (zero action)", "issue 14 reference"}
    assert test["best blind constant"]["candidate"] == top[0]["candidate"]
    assert test["issue 14 reference"]["candidate"] == list(REFERENCE)
    for row in test.values():
        assert row["episodes"] == 2 and 0.0 <= row["success"]["mean"] <= 1.0
        assert row["distance"]["low"] <= row["distance"]["mean"] <= row["distance"]["high"]
    action = "(" + ", ".join(f"{v:+.1f}" for v in top[0]["candidate"]) + ")"
    assert f"| flat | best blind constant | {action} |" in markdown(results, "x")


def test_the_main_jobs_base_action_is_the_searched_best_on_mixed(tmp_path):
    """The package's best_blind.json (agents.config.best_blind_action) is the search's pick,
    written by ``--ship``: they cannot drift."""
    import json
    from pathlib import Path

    import pytest

    from agents.config import best_blind_action, best_blind_path
    from estimator.fileio import read_results
    from studies.blind_baseline import ship_best

    results = Path(__file__).resolve().parents[1] / "results/blind_baseline"
    search = read_results(results)
    picked = search["test"]["mixed"]["best blind constant"]
    assert tuple(picked["candidate"]) == best_blind_action("mixed")
    shipped = json.loads(best_blind_path().read_text())
    assert shipped["source"] == "results/blind_baseline"
    assert shipped["chosen_on"]["validation_courses"] == search["episodes"]
    for terrain, by_policy in search["test"].items():
        assert list(best_blind_action(terrain)) == by_policy["best blind constant"]["candidate"]
    # Shipping the search again writes the same picks and provenance.
    assert ship_best(results, tmp_path / "best_blind.json") == {**shipped,
                                                                "source": results.as_posix()}
    assert best_blind_action("mixed", tmp_path / "best_blind.json") == best_blind_action()
    leveling = tmp_path / "leveling.json"
    leveling.write_text(json.dumps({**search, "leveling": True}))
    with pytest.raises(ValueError, match="leveling reflex"):
        ship_best(leveling, tmp_path / "other.json")


def test_the_search_walks_with_the_leveling_reflex_when_asked(tmp_path):
    """``--leveling`` reaches every course's env, and the reports say it was on."""
    import json

    from studies.blind_baseline import main

    argv = ["--clearance", "1", "--step-length", "0", "--touchdown", "1", "--episodes", "1",
            "--test-episodes", "2", "--terrains", "steps", "--workers", "1",
            "--course-length", "2"]
    main([*argv, "--out", str(tmp_path / "off")])
    main([*argv, "--leveling", "--out", str(tmp_path / "on")])
    off, on = (json.loads((tmp_path / s / "results.json").read_text()) for s in ("off", "on"))
    assert off["leveling"] is False and on["leveling"] is True
    assert on["command"].endswith("--leveling") and "--leveling" not in off["command"]
    # The same validation course, walked otherwise.
    assert off["validation_runs"][0]["seed"] == on["validation_runs"][0]["seed"]
    assert off["validation_runs"][0]["distance"] != on["validation_runs"][0]["distance"]
    assert "leveling reflex on" in (tmp_path / "on" / "results.md").read_text()
    assert "leveling reflex" not in (tmp_path / "off" / "results.md").read_text()


def test_a_leveling_search_never_writes_over_the_study_baseline_by_default(tmp_path,
                                                                          monkeypatch):
    from studies.blind_baseline import main

    monkeypatch.chdir(tmp_path)
    main(["--clearance", "1", "--step-length", "0", "--touchdown", "1", "--episodes", "1",
          "--test-episodes", "2", "--terrains", "flat", "--workers", "1",
          "--course-length", "2", "--leveling"])
    assert (tmp_path / "results/blind_baseline_leveling/results.json").is_file()
    assert not (tmp_path / "results/blind_baseline").exists()
