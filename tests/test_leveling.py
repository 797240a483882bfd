"""Body leveling (quadenv.leveling): the offsets' geometry, the targets it moves, the env's
switch, and its effect on a real slab course in PyBullet."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from estimator.kinematics import LegGeometry, forward_kinematics
from quadenv.event_env import QuadImpactEventEnv, leveling_params
from quadenv.events import MAX_REACH, EventTrot, ReflexParams
from quadenv.leveling import LevelingParams, leg_offsets, level_block
from quadenv.terrain import Box, Course
from quadenv.trot import TrotParams

GEOMETRY = LegGeometry()
# FL, FR, HL, HR hips at (+-0.3, +-0.1) m in the body frame.
HIPS = np.array([[0.3, 0.1, 0.0], [0.3, -0.1, 0.0], [-0.3, 0.1, 0.0], [-0.3, -0.1, 0.0]])
FL, FR, HL, HR = range(4)
UNDAMPED = LevelingParams(pitch_gain=1.0, roll_gain=1.0, rate_time=0.0, limit=0.15)


def test_offsets_level_a_rigid_body_at_unit_gain() -> None:
    """At gain 1 the offsets are the length changes that level the hips: a hip at body
    (x, y) under small (roll, pitch) sits -x pitch + y roll above the level plane."""
    roll, pitch = 0.05, -0.08
    dz = leg_offsets(np.array([roll, pitch]), np.zeros(3), HIPS, UNDAMPED)
    hip_height = -HIPS[:, 0] * np.sin(pitch) + HIPS[:, 1] * np.sin(roll)
    np.testing.assert_allclose(dz, hip_height, rtol=5e-3)  # small-angle form


def test_offsets_signs() -> None:
    nose_down = leg_offsets(np.array([0.0, 0.2]), np.zeros(3), HIPS, UNDAMPED)
    assert nose_down[FL] < 0 and nose_down[FR] < 0  # front feet reach lower
    assert nose_down[HL] > 0 and nose_down[HR] > 0
    left_up = leg_offsets(np.array([0.2, 0.0]), np.zeros(3), HIPS, UNDAMPED)
    assert left_up[FL] > 0 and left_up[HL] > 0  # left feet draw in
    assert left_up[FR] < 0 and left_up[HR] < 0


def test_rates_add_damping_and_offsets_are_clipped() -> None:
    params = LevelingParams(pitch_gain=1.0, roll_gain=2.0, rate_time=0.05, limit=0.06)
    level = np.zeros(2)
    pitching = leg_offsets(level, np.array([0.0, 1.0, 0.0]), HIPS, params)
    # A nose-down pitch rate of 1 rad/s reads as 0.05 rad of pitch.
    np.testing.assert_allclose(pitching, -HIPS[:, 0] * 0.05)
    rolling = leg_offsets(level, np.array([1.0, 0.0, 0.0]), HIPS, params)
    np.testing.assert_allclose(rolling, 2.0 * HIPS[:, 1] * 0.05)
    assert np.all(np.abs(pitching) < 0.06)  # within the limit: not clipped
    big = leg_offsets(np.array([0.0, 0.6]), np.zeros(3), HIPS, params)
    np.testing.assert_allclose(np.abs(big), 0.06)


def test_bad_readings_and_gains_are_refused() -> None:
    with pytest.raises(ValueError, match="non-finite IMU"):
        leg_offsets(np.array([np.nan, 0.0]), np.zeros(3), HIPS, LevelingParams())
    with pytest.raises(ValueError, match="LevelingParams"):
        LevelingParams(roll_gain=-1.0)
    with pytest.raises(ValueError, match="LevelingParams"):
        LevelingParams(limit=0.3)


def _planned_block(ticks: int = 60):
    gait = EventTrot(TrotParams(), ReflexParams(), GEOMETRY, 1e-3, events=False)
    nominal = np.tile(TrotParams().nominal, (4, 1))
    return gait.plan(nominal, np.tile(ReflexParams().nominal, (4, 1)), ticks)


def test_level_block_moves_the_feet_and_keeps_the_joint_rates() -> None:
    block = _planned_block()
    offsets = np.array([-0.03, 0.02, 0.05, -0.06])
    moved = level_block(block, offsets, GEOMETRY, MAX_REACH)
    np.testing.assert_allclose(forward_kinematics(moved.q_des, GEOMETRY),
                               block.foot + np.stack([np.zeros(4), offsets], -1), atol=1e-9)
    np.testing.assert_array_equal(moved.dq_des, block.dq_des)
    np.testing.assert_array_equal(moved.swing, block.swing)
    unmoved = level_block(block, np.zeros(4), GEOMETRY, MAX_REACH)
    np.testing.assert_allclose(unmoved.q_des, block.q_des, atol=1e-9)


def test_level_block_keeps_a_stretched_leg_within_reach() -> None:
    block = _planned_block()
    stretched = level_block(block, np.full(4, -0.15), GEOMETRY, MAX_REACH)
    radius = np.hypot(stretched.foot[..., 0], stretched.foot[..., 1])
    assert radius.max() <= MAX_REACH * (GEOMETRY.link1 + GEOMETRY.link2) + 1e-12
    assert np.all(np.isfinite(stretched.q_des)) and np.all(np.isfinite(stretched.dq_des))


def test_env_switch_forms() -> None:
    assert leveling_params(False) is None and leveling_params(None) is None
    assert leveling_params(True) == LevelingParams()
    assert leveling_params({"roll_gain": 3.0}) == LevelingParams(roll_gain=3.0)
    with pytest.raises(ValueError, match="pitch_gain, roll_gain"):
        leveling_params({"gain": 1.0})
    with pytest.raises(TypeError, match="leveling must be"):
        leveling_params("on")


def _rollout(steps: int, seed: int = 3, **kwargs) -> np.ndarray:
    env = gym.make("quadenv:QuadImpactEvents-v0", terrain="steps", **kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(1)
    out = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 28).astype(np.float32))
        out.append(obs)
        if terminated or truncated:
            break
    env.close()
    return np.array(out)


def test_leveling_off_is_the_gait_as_before_and_on_changes_it() -> None:
    default = _rollout(20, channel="estimated")
    np.testing.assert_array_equal(_rollout(20, channel="estimated", leveling=False), default)
    leveled = _rollout(20, channel="estimated", leveling=True)
    assert leveled.shape == default.shape and not np.array_equal(leveled, default)


def test_leveled_env_pickles_with_its_gains() -> None:
    env = QuadImpactEventEnv(channel="blind", leveling={"roll_gain": 3.0})
    copy = pickle.loads(pickle.dumps(env))
    assert copy.leveling == LevelingParams(roll_gain=3.0)
    env.close()
    copy.close()


def _peak_tilt(leveling: bool) -> tuple[float, float, float]:
    """Peak |roll| and |pitch| (true attitude, rad) of the blind trot walking up and down a
    7 cm slab, with the constant action of the best blind gait on steps, and the peak
    |info["leveling_offset"]| (m)."""
    course = Course(kind="steps", difficulty=1.0, finish_x=4.0, width=1.2,
                    boxes=(Box(1.2, 2.4, 0.0, 0.07, "step"),))
    env = QuadImpactEventEnv(terrain="steps", channel="blind", course_length=4.0,
                             leveling=leveling)
    _, info = env.reset(seed=0, options={"course": course})
    assert info["leveling_offset"].shape == (4,) and not info["leveling_offset"].any()
    action = np.zeros(28, dtype=np.float32)
    action[:12] = np.tile([1.0, 0.0, 1.0], 4)
    peaks, peak_offset = np.zeros(2), 0.0
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(action)
        _, rpy, _, _ = env._robot.base_state()
        peaks = np.maximum(peaks, np.abs(rpy[:2]))
        peak_offset = max(peak_offset, float(np.abs(info["leveling_offset"]).max()))
        if terminated or truncated:
            break
    env.close()
    return float(peaks[0]), float(peaks[1]), peak_offset


def test_leveling_cuts_the_tilt_over_a_slab() -> None:
    """Measured when written: peak pitch 0.34 -> 0.20 rad, roll 0.26 -> 0.11 rad."""
    roll_off, pitch_off, offset_off = _peak_tilt(False)
    roll_on, pitch_on, offset_on = _peak_tilt(True)
    assert pitch_on < 0.7 * pitch_off, (pitch_on, pitch_off)
    assert roll_on < 0.7 * roll_off, (roll_on, roll_off)
    # info reports the reflex: nothing when off; on the slab, up to its limit.
    assert offset_off == 0.0
    assert 0.01 < offset_on <= LevelingParams().limit, offset_on


def test_a_tiny_pilot_runs_every_controller_both_ways_on_the_same_courses(tmp_path) -> None:
    from agents.policy import pretrained_dir
    from studies.leveling_pilot import CONTROLLERS, main

    # A second seed of the shipped policy's arm, from the study's archive.
    other_seed = Path(__file__).resolve().parents[1] / "results/study/runs/estimated-s3"
    main(["--episodes", "2", "--terrains", "steps", "--workers", "1", "--course-length",
          "1.5", "--policy", str(pretrained_dir()), str(other_seed),
          "--out", str(tmp_path / "out")])
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    names = ("nominal gait", "best blind constant", "shipped policy", "policy estimated-s3")
    assert set(results["table"]) == {f"steps/{c}" for c in names}
    rows = results["rows"]
    assert len(rows) == (len(CONTROLLERS) + 1) * 2 * 2
    for controller in names:
        off, on = ([r for r in rows if r["controller"] == controller and r["leveling"] == s]
                   for s in (False, True))
        assert [r["seed"] for r in off] == [r["seed"] for r in on] == [1010000, 1010001]
        # The switch reached the env: the same course walked otherwise.
        assert [r["distance"] for r in off] != [r["distance"] for r in on]
        change = results["table"][f"steps/{controller}"]["on"]["distance_change"]
        assert change["mean"] == pytest.approx(
            np.mean([b["distance"] - a["distance"] for a, b in zip(off, on, strict=True)]))
    # Two seeds of one arm; with no blind policy, no comparison.
    arm = results["arms"]["steps"]["success"]["estimated"]
    assert sorted(arm["policies"]) == ["policy estimated-s3", "shipped policy"]
    assert "minus blind, on" not in arm
    text = (tmp_path / "out" / "results.md").read_text()
    assert "| steps | shipped policy | on |" in text
    assert "| steps | success | estimated | 2 |" in text


def test_the_pilot_refuses_a_run_without_a_final_policy(tmp_path) -> None:
    from studies.leveling_pilot import main

    with pytest.raises(SystemExit):
        main(["--policy", str(tmp_path), "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


def test_the_pilot_refuses_one_policy_under_two_folders(tmp_path, capsys) -> None:
    import shutil

    from agents.policy import pretrained_dir
    from studies.leveling_pilot import main, run_pilot, same_policies

    # A copy would count the shipped policy as two seeds of its arm.
    copy = tmp_path / "copy"
    shutil.copytree(pretrained_dir(), copy)
    with pytest.raises(SystemExit):
        main(["--policy", str(pretrained_dir()), str(copy), "--out", str(tmp_path / "out")])
    assert "hold the same final model" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="same final model"):
        run_pilot(("steps",), 2, 1, Path("unused.json"), (pretrained_dir(), copy),
                  controllers=("policy",))
    other_seed = Path(__file__).resolve().parents[1] / "results/study/runs/estimated-s3"
    assert same_policies([pretrained_dir(), other_seed]) == []


def test_arms_are_compared_seed_by_seed() -> None:
    from studies.leveling_pilot import compare_arms

    rng = np.random.default_rng(0)
    # Two blind and three estimated "policies" on the same 50 courses; estimated succeeds
    # more, and the reflex adds to both.
    rate = {("blind", False): 0.3, ("blind", True): 0.6, ("estimated", False): 0.5,
            ("estimated", True): 0.8}
    arms = {"b0": "blind", "b1": "blind", "e0": "estimated", "e1": "estimated",
            "e2": "estimated"}
    rows = [{"terrain": "mixed", "controller": label, "leveling": on, "seed": i,
             "success": float(u < rate[arm, on]), "fall": float(u >= rate[arm, on])}
            for label, arm in arms.items() for on in (False, True)
            for i, u in enumerate(rng.random(50))]
    out = compare_arms(rows, arms, ["mixed"])["mixed"]
    for metric, key in (("success", "success"), ("falls", "fall")):
        for arm in ("blind", "estimated"):
            e = out[metric][arm]
            assert e["policies"] == sorted(k for k, v in arms.items() if v == arm)
            for setting, on in (("off", False), ("on", True)):
                values = [r[key] for r in rows if arms[r["controller"]] == arm
                          and r["leveling"] == on]
                assert e[setting]["mean"] == pytest.approx(np.mean(values))
                assert e[setting]["low"] <= e[setting]["mean"] <= e[setting]["high"]
            assert e["on - off"]["t_test"] == "paired"
            assert e["on - off"]["difference"] == pytest.approx(
                e["on"]["mean"] - e["off"]["mean"])
        versus = out[metric]["estimated"]["minus blind, on"]
        assert versus["t_test"] == "Welch" and versus["seeds"] == [3, 2]
        assert versus["difference"] == pytest.approx(
            out[metric]["estimated"]["on"]["mean"] - out[metric]["blind"]["on"]["mean"])
        assert "minus blind, on" not in out[metric]["blind"]
    assert out["success"]["estimated"]["minus blind, on"]["difference"] > 0.1
    assert out["success"]["blind"]["on - off"]["interval"]["low"] > 0
    assert compare_arms(rows, {}, ["mixed"]) == {}
