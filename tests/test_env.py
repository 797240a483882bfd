"""``QuadImpactEnv`` in real PyBullet: API conformance, determinism, rewards, walking, the
in-env estimator against PyBullet's contacts, vectorisation, pickling and resource leaks."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pybullet
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import quadenv
from quadenv.env import QuadImpactEnv
from quadenv.randomization import DomainRandomization

IMPACT_MODES = ({}, {"channel": "true"}, {"channel": "none"},
                {"channel": "estimated_with_std"})


def rollout(env: gym.Env, seed: int, n_steps: int, action_seed: int | None = None):
    """Observations, rewards and infos of ``n_steps`` (zero or seeded random actions)."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(n_steps):
        action = rng.uniform(-1, 1, 12) if action_seed is not None else np.zeros(12)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), infos


@pytest.mark.parametrize("env_id", list(quadenv.ENV_IDS))
@pytest.mark.parametrize("kwargs", IMPACT_MODES, ids=["estimated", "true", "none", "std"])
def test_checkers_pass_without_warnings(env_id, kwargs) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, **kwargs)
        # The render check would open every render mode, "human" too, which needs a display;
        # rgb_array is checked below.
        check_env(env.unwrapped, skip_render_check="DISPLAY" not in os.environ)
        sb3_check_env(env.unwrapped, warn=True)
        env.close()


def test_layouts_and_spaces() -> None:
    sizes = {}
    for kwargs in IMPACT_MODES:
        env = gym.make("QuadImpact-v0", **kwargs)
        layout = env.unwrapped.layout
        assert env.observation_space.shape == (layout.size,)
        sizes[str(kwargs)] = layout.size
        assert ("impact_force" in layout) == (kwargs.get("channel") != "none")
        env.close()
    assert list(sizes.values()) == [59, 59, 47, 67]
    # The env keeps its own 20 s limit (any rate); the registration adds no TimeLimit.
    assert gym.spec("QuadImpact-v0").max_episode_steps is None
    env = QuadImpactEnv()
    assert env.max_episode_steps == quadenv.MAX_EPISODE_STEPS == 834 and env.ticks_per_step == 12
    assert QuadImpactEnv(control_hz=1000.0).max_episode_steps == 800
    env.close()


def test_make_in_a_fresh_process_with_no_other_import() -> None:
    code = ("import gymnasium as gym; env = gym.make('quadenv:QuadImpact-v0'); "
            "obs, _ = env.reset(seed=0); obs, *_ = env.step(env.action_space.sample()); "
            "print(obs.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert "(59,)" in out.stdout


def steps_with_resets(env: gym.Env, seed: int, n_steps: int, action_seed: int):
    """Exactly ``n_steps`` random-action steps; episodes that end are reset without a seed
    (the env's generator carries on), as a training loop does."""
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    observations, rewards, episodes = [obs], [], 1
    for _ in range(n_steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 12))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            obs, _ = env.reset()
            observations.append(obs)
            episodes += 1
    return np.array(observations), np.array(rewards), episodes


def test_same_seed_same_run_other_seed_other_terrain() -> None:
    env = gym.make("QuadImpact-v0")
    obs_a, rew_a, episodes = steps_with_resets(env, seed=11, n_steps=300, action_seed=4)
    course_a = env.unwrapped.course
    obs_b, rew_b, _ = steps_with_resets(env, seed=11, n_steps=300, action_seed=4)
    assert episodes > 1  # the unseeded resets are covered too
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    env.reset(seed=12)
    assert env.unwrapped.course != course_a
    env.close()


def test_reward_is_the_sum_of_its_terms() -> None:
    env = gym.make("QuadImpactObstacles-v0")
    _, rewards, infos = rollout(env, seed=3, n_steps=200, action_seed=1)
    totals = [sum(info["reward_terms"].values()) for info in infos[1:]]
    np.testing.assert_allclose(rewards, totals, rtol=1e-12, atol=1e-12)
    assert min(info["reward_terms"]["energy"] for info in infos[1:]) < 0
    assert max(info["reward_terms"]["forward"] for info in infos[1:]) > 0
    env.close()


def test_zero_action_walks_on_flat_ground_and_the_estimator_sees_the_contacts() -> None:
    """20 s of the nominal trot; the estimator's contact state against PyBullet's (>= 1 N)."""
    env = gym.make("QuadImpactFlat-v0", course_length=50.0)
    _, _, infos = rollout(env, seed=0, n_steps=800)
    assert len(infos) == 801, f"episode ended early: {infos[-1].get('fall')}"
    assert all(info["fall"] == "" for info in infos[1:])
    distance = infos[-1]["x_position"]
    assert distance >= 2.0  # measured: 9.4 m
    estimated = np.concatenate([info["estimated_contact_ticks"] for info in infos[1:]])
    true = np.concatenate([info["true_contact_ticks"] for info in infos[1:]])
    agreement = (estimated == true).mean()
    assert agreement >= 0.90, f"contact agreement {agreement:.3f}"  # measured: 0.960
    assert 0.3 < true.mean() < 0.7  # a trot: about half the ticks in stance
    env.close()


def test_last_swing_is_the_trot_clocks_swing_per_tick() -> None:
    """``last_swing`` covers ``last_block``'s ticks: none in the settle block, then per step
    the clock's swing (phase + leg offset < swing fraction), ending in the info's swing."""
    from quadenv.trot import LEG_PHASE_OFFSET

    env = gym.make("QuadImpactFlat-v0")
    base = env.unwrapped
    assert base.last_swing is None  # before reset
    env.reset(seed=4)
    assert base.last_swing.shape == (base.last_block[0].q.shape[0], 4)
    assert not base.last_swing.any()
    rng = np.random.default_rng(0)
    for _ in range(12):
        gait = base.gait
        times = gait.time + np.arange(1, base.ticks_per_step + 1) * gait.dt
        clock = np.mod(times[:, None] / gait.params.period + LEG_PHASE_OFFSET, 1.0)
        _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 12))
        np.testing.assert_array_equal(base.last_swing, clock < gait.params.swing_fraction)
        np.testing.assert_array_equal(base.last_swing[-1], info["swing"])
        assert not terminated
    env.close()


def test_true_impact_channel_is_pybullets_contact() -> None:
    env = gym.make("QuadImpactFlat-v0", channel="true")
    obs, _, infos = rollout(env, seed=1, n_steps=40)
    layout = env.unwrapped.layout
    flags = obs[1:, layout["impact_flag"]]
    last_tick = np.array([info["true_contact_ticks"][-1] for info in infos[1:]])
    np.testing.assert_array_equal(flags, last_tick)
    force = obs[1:, layout["impact_force"]].reshape(-1, 4, 2)
    assert np.all(force[flags.astype(bool)][:, 1] > 0)  # the ground pushes the feet up
    assert "estimated_force" in infos[-1]  # the estimator runs for info in every mode
    env.close()


def test_observations_stay_finite_and_in_bounds_under_random_actions() -> None:
    env = gym.make("QuadImpact-v0", channel="estimated_with_std")
    for seed in range(3):
        obs, _, infos = rollout(env, seed=seed, n_steps=800, action_seed=seed)
        assert np.all(np.isfinite(obs))
        assert all(env.observation_space.contains(o) for o in obs)
        assert {"x_position", "swing", "true_normal_force", "estimated_force",
                "estimated_detected", "reward_terms", "is_success", "fall"} <= set(infos[-1])
    env.close()


def test_bad_actions_raise_and_out_of_range_actions_are_clipped() -> None:
    env = gym.make("QuadImpact-v0")
    env.reset(seed=0)
    for bad in (np.full(12, np.nan), np.r_[np.zeros(11), np.inf]):
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(bad)
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        env.step(np.zeros(3))
    obs, *_ = env.step(np.full(12, 5.0))
    np.testing.assert_array_equal(obs[env.unwrapped.layout["last_action"]], 1.0)
    env.close()


def test_bad_arguments_raise() -> None:
    for kwargs, message in (({"terrain": "lava"}, "terrain must be one of"),
                            ({"difficulty": 2.0}, "difficulty"),
                            ({"channel": "sensor"}, "channel must be one of"),
                            ({"policy_hz": 33.0}, "policy_hz"),
                            ({"control_hz": 500.0, "policy_hz": 40.0}, "policy_hz"),  # 12.5 ticks
                            ({"control_hz": 50.0}, "control_hz"),
                            ({"render_mode": "ascii"}, "render_mode")):
        with pytest.raises(ValueError, match=message):
            QuadImpactEnv(**kwargs)
    with pytest.raises(TypeError, match="DomainRandomization"):
        QuadImpactEnv(randomization=True)
    with pytest.raises(RuntimeError, match="reset"):
        QuadImpactEnv().step(np.zeros(12))


def test_a_500_hz_control_tick_keeps_time_spans_and_walks() -> None:
    """control_hz=500: one 2 ms physics step per tick; the gait, the estimator's windows and
    the step keep their spans in time, and the nominal trot still walks."""
    env = QuadImpactEnv(terrain="flat", control_hz=500.0, policy_hz=500.0 / 12,
                        estimator="ann-ukf")
    obs, info = env.reset(seed=0)
    assert env.ticks_per_step == 12 and env.dt == pytest.approx(0.024)
    assert env.scene.time_step == pytest.approx(2e-3) and env.gait.dt == pytest.approx(2e-3)
    assert env.estimator.dt == pytest.approx(2e-3) and env.estimator.impact.accel_window == 2
    start = info["x_position"]
    for _ in range(int(4.0 / env.dt)):
        obs, _, terminated, truncated, info = env.step(np.zeros(12))
        assert np.all(np.isfinite(obs)) and not terminated
    record, estimate = env.last_block
    assert record.q.shape[0] == estimate.force.shape[0] == 12
    assert info["x_position"] - start > 1.2  # ~0.47 m/s, as at 1 kHz
    env.close()


@pytest.mark.skipif("DISPLAY" in os.environ, reason="checks the headless error")
def test_human_rendering_without_a_display_says_so() -> None:
    with pytest.raises(RuntimeError, match="rgb_array"):
        QuadImpactEnv(render_mode="human")


def test_rgb_array_rendering_and_record_video(tmp_path) -> None:
    env = gym.make("QuadImpact-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env_render_passive_checker(env.unwrapped)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 10
    env.close()
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("QuadImpact-v0", render_mode="rgb_array"), str(tmp_path / "v"),
                      episode_trigger=lambda episode: True)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(12))
    env.close()
    videos = list((tmp_path / "v").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_domain_randomisation_is_seeded_and_off_by_default() -> None:
    plain = gym.make("QuadImpact-v0")
    plain.reset(seed=0)
    assert plain.unwrapped.physics.mass_scale == 1.0
    env = gym.make("QuadImpact-v0", randomization=DomainRandomization())
    draws = []
    for seed in (0, 0, 1):
        env.reset(seed=seed)
        draws.append(env.unwrapped.physics)
    assert draws[0] == draws[1] and draws[0] != draws[2]
    assert draws[0].friction != 0.8 and draws[0].motor.torque_constant != 0.08
    robot = env.unwrapped.robot
    base_mass = robot.client.getDynamicsInfo(robot.body_id, -1)[0]
    assert base_mass == pytest.approx(7.0 * draws[2].mass_scale)
    env.close()
    plain.close()


def test_pickle_rebuilds_an_identical_env() -> None:
    env = gym.make("QuadImpactSteps-v0", difficulty=0.5, channel="true")
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.difficulty == 0.5 and clone.channel == "true"
    a, _, _ = rollout(env.unwrapped, seed=2, n_steps=50, action_seed=0)
    b, _, _ = rollout(clone, seed=2, n_steps=50, action_seed=0)
    np.testing.assert_array_equal(a, b)
    env.close()
    clone.close()




def _connected_clients() -> int:
    return sum(pybullet.isConnected(physicsClientId=i) for i in range(1024))


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("VmRSS missing")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_make_close_cycles_leak_no_clients_and_no_memory() -> None:
    clients = _connected_clients()

    def cycle() -> None:
        env = gym.make("QuadImpact-v0")
        env.reset(seed=0)
        env.step(np.zeros(12))
        env.close()

    for _ in range(50):  # warm-up: caches, allocator pools
        cycle()
    before = _rss_mib()
    for _ in range(500):
        cycle()
    growth = _rss_mib() - before
    assert _connected_clients() == clients
    assert growth < 20.0, f"RSS grew {growth:.1f} MiB over 500 cycles"  # measured: 0.2 MiB


def test_impact_obs_is_a_deprecated_name_of_channel() -> None:
    with pytest.warns(DeprecationWarning, match="use channel='none'"):
        env = QuadImpactEnv(impact_obs="none", course_length=1.5)
    assert env.channel == "none" and env.layout.size == 47
    with pytest.warns(DeprecationWarning, match="channel"):
        assert env.impact_obs == "none"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the clone is made with channel: no warning
        clone = pickle.loads(pickle.dumps(env))
    assert clone.channel == "none"
    env.close()
    clone.close()
    with pytest.raises(ValueError, match="give the impact channel once"):
        QuadImpactEnv(channel="true", impact_obs="none")
    # A saved policy's layout signature keeps its key, so the shipped policies still match.
    from quadenv.observation import observation_layout

    assert observation_layout("true").signature()["impact_obs"] == "true"


def test_the_env_truncates_its_own_episode_after_20_simulated_seconds() -> None:
    """No TimeLimit wrapper: the env itself ends the episode at 20 s simulated, whatever
    its rate (834 steps of 24 ms at 500 Hz), as truncation (not termination)."""
    env = QuadImpactEnv(terrain="flat", course_length=50.0, channel="none")
    env.reset(seed=3)
    for step in range(1, env.max_episode_steps + 1):
        _, _, terminated, truncated, info = env.step(np.zeros(12))
        assert not terminated, info["fall"]
        assert truncated == (step == env.max_episode_steps)
    assert step * env.dt == pytest.approx(20.0, abs=env.dt)
    env.close()


def test_info_has_the_any_link_truth_of_each_leg() -> None:
    """QuadImpact-v0's info, as the event env's: contact on any link of the leg per tick
    (foot contact implies it) and its peak normal force, from the step's record."""
    env = QuadImpactEnv(terrain="obstacles")
    _, info = env.reset(seed=5)
    assert info["true_leg_contact_ticks"].shape == (env.ticks_per_step, 4)
    rng = np.random.default_rng(0)
    for _ in range(60):
        _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 12))
        record, _ = env.last_block
        np.testing.assert_array_equal(info["true_leg_contact_ticks"], record.leg_normal >= 1.0)
        np.testing.assert_array_equal(info["true_leg_normal_force"], record.leg_normal.max(0))
        assert not np.any(info["true_contact_ticks"] & ~info["true_leg_contact_ticks"])
        if terminated:
            break
    env.close()
