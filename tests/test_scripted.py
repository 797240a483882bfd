"""The scripted controller's rules on hand-made observations, its episode runner in
PyBullet, and the study's statistics."""

from __future__ import annotations

import numpy as np
import pytest

from quadenv.observation import DEFAULT_HISTORY, event_observation_layout
from quadenv.scripted import (
    HIGH_CLEARANCE,
    HIND_DELAY,
    RULES_HISTORY,
    STEER_LIMIT,
    ScriptedController,
)
from studies.scripted import run_course, summarise, targets
from studies.stats import bootstrap_interval

LAYOUT = event_observation_layout("estimated")
DT = 0.025


def observation(**blocks) -> np.ndarray:
    obs = np.zeros(LAYOUT.size, np.float32)
    for name, value in blocks.items():
        obs[LAYOUT[name]] = value
    return obs


def test_heading_hold_steers_back_in_every_arm() -> None:
    for channel in ("blind", "estimated"):
        layout = event_observation_layout(channel)
        controller = ScriptedController(layout, channel, DT)
        obs = np.zeros(layout.size, np.float32)
        obs[layout["angular_velocity"]] = (0.0, 0.0, 1.0)  # turning left
        for _ in range(8):
            action = controller(obs)
        step = action[1:12:3]
        assert step[0] > 0 and step[2] > 0 and step[1] < 0 and step[3] < 0  # left legs longer
        assert np.abs(step).max() <= STEER_LIMIT


def test_front_collision_raises_the_front_pair_now_and_the_hind_pair_later() -> None:
    controller = ScriptedController(LAYOUT, "estimated", DT)
    hit = np.zeros(12)
    hit[0] = 1.0  # FL, newest step
    first = controller(observation(contact_unexpected_contact=hit))
    assert first[0] == first[3] == HIGH_CLEARANCE and first[6] == first[9] == 0.0
    quiet = observation()
    actions = [controller(quiet) for _ in range(int(HIND_DELAY[1] / DT) + 2)]
    hind_high = [k for k, a in enumerate(actions, 1) if a[6] == HIGH_CLEARANCE]
    assert hind_high and hind_high[0] * DT == pytest.approx(HIND_DELAY[0], abs=DT)
    assert actions[-1][6] == 0.0  # and back down after the window


def test_terrain_following_moves_the_pairs_not_the_sides() -> None:
    controller = ScriptedController(LAYOUT, "estimated", DT, terrain_following=True)
    height = np.zeros(12)
    height[:4] = (0.08, 0.06, 0.0, 0.0)  # the front pair found a slab
    action = controller(observation(contact_touchdown_height=height))
    offsets = action[2:12:3]
    assert offsets[0] == offsets[1] > 0 and offsets[2] == offsets[3] < 0
    plain = ScriptedController(LAYOUT, "estimated", DT)(observation(
        contact_touchdown_height=height))
    assert np.all(plain[2:12:3] == 0)  # off by default


def test_run_course_on_flat_ground() -> None:
    row = run_course("flat", "estimated", 1_030_000)
    assert row["success"] == 1.0 and row["fall"] == 0.0 and row["distance"] > 5.5
    assert row["early_touchdowns"] + row["late_touchdowns"] > 0 and row["peak_force"] > 50


def test_bootstrap_interval_and_paired_differences() -> None:
    rng = np.random.default_rng(0)
    values = rng.random(100) < 0.7
    mean, low, high = bootstrap_interval(values)
    assert low < mean < high and mean == pytest.approx(0.7, abs=0.1) and high - low < 0.25
    assert bootstrap_interval(np.ones(5)) == (1.0, 1.0, 1.0)
    rows = [{"terrain": "steps", "channel": c, "seed": s, "success": float(c == "estimated"),
             "fall": 0.0, "distance": 1.0, "peak_force": 100.0, "early_touchdowns": 0,
             "late_touchdowns": 0, "collisions": 0}
            for c in ("blind", "estimated", "true") for s in range(10)]
    summary = summarise(rows, ("blind", "estimated", "true"))
    assert summary["steps"]["differences"]["estimated - blind"]["success"] == (1.0, 1.0, 1.0)
    met = {t["target"]: t["met"] for t in targets(summary)}
    assert met["success >= blind + 0.20, intervals apart"]
    assert met["success within 0.10 of true"]  # estimated above true: within


def test_leveling_reaches_the_scripted_controllers_env(tmp_path) -> None:
    import json

    from studies.scripted import main

    argv = ["--episodes", "2", "--terrains", "steps", "--channels", "blind", "--workers", "1"]
    main([*argv, "--out", str(tmp_path / "off")])
    main([*argv, "--leveling", "--out", str(tmp_path / "on")])
    off, on = (json.loads((tmp_path / s / "results.json").read_text()) for s in ("off", "on"))
    assert off["leveling"] is False and on["leveling"] is True
    assert on["command"].endswith("--leveling")
    assert [r["seed"] for r in off["runs"]] == [r["seed"] for r in on["runs"]]
    assert [r["distance"] for r in off["runs"]] != [r["distance"] for r in on["runs"]]


def test_the_estimated_channel_runs_any_registered_estimator(tmp_path) -> None:
    """``--estimators``: the estimated channel once per named estimator, on the same
    courses, each arm's env running that estimator through the protocol."""
    import json

    from studies.scripted import _ENVS, TERRAIN_ENVS, main

    row = run_course("flat", "estimated[oracle]", 1_030_000)
    env = _ENVS[(TERRAIN_ENVS["flat"], "estimated[oracle]", False)].unwrapped
    assert (env.channel, env.estimator.name, row["channel"]) == (
        "estimated", "oracle", "estimated[oracle]")
    main(["--episodes", "2", "--terrains", "flat", "--channels", "blind", "estimated",
          "--estimators", "momentum-hybrid", "oracle", "--workers", "1",
          "--out", str(tmp_path)])
    results = json.loads((tmp_path / "results.json").read_text())
    flat = results["summary"]["flat"]
    assert set(flat["channels"]) == {"blind", "estimated", "estimated[oracle]"}
    assert "estimated[oracle] - estimated" in flat["differences"]
    assert "--estimators momentum-hybrid oracle" in results["command"]
    assert results["default_estimator"] == "momentum-hybrid"
    with pytest.raises(SystemExit):
        main(["--episodes", "2", "--estimators", "nope", "--out", str(tmp_path)])


def test_the_rules_read_the_same_recent_steps_whatever_the_observation_history() -> None:
    """A longer contact history (a policy's memory) leaves the rules as they were tried:
    a collision older than RULES_HISTORY steps raises nothing."""
    layout = event_observation_layout("estimated", history=8)

    def first_action(step: int) -> np.ndarray:
        obs = np.zeros(layout.size, np.float32)
        hit = np.zeros(8 * 4)
        hit[4 * step] = 1.0  # FL, ``step`` steps back (newest first)
        obs[layout["contact_unexpected_contact"]] = hit
        return ScriptedController(layout, "estimated", DT)(obs)

    assert first_action(RULES_HISTORY - 1)[0] == HIGH_CLEARANCE
    assert first_action(RULES_HISTORY)[0] == 0.0
    assert RULES_HISTORY == DEFAULT_HISTORY  # the env's default observation: every step read
