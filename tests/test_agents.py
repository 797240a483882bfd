"""Training, saving, reloading and evaluating SB3 agents on the real env (tiny budgets)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.config import TrainConfig, load_run_config
from agents.evaluate import evaluate_policy
from agents.factory import ALGORITHMS, POLICIES, LayoutMismatchError
from agents.policy import SavedPolicy
from agents.progress import ProgressBarCallback
from agents.rollout import VALIDATION_SEED_BASE, run_episode, summarise
from agents.training import latest_checkpoint, train

REPO = Path(__file__).resolve().parents[1]
# Short courses (the finish 1.5 m out) keep episodes, and so evaluations, short.
TINY = {"ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
        "sac": {"learning_starts": 100, "batch_size": 64, "buffer_size": 5000}}
TINY["recurrent_ppo"], TINY["tqc"] = TINY["ppo"], TINY["sac"]
# Everything in the training process: DummyVecEnv and inline evaluations. Each process the
# defaults start (one per SubprocVecEnv env, one for the evaluations) imports torch and SB3
# again, which costs more than the tiny run itself. PPO's smoke run keeps both defaults
# (SubprocVecEnv and the evaluation worker), the in-or-out-of-process test the worker.
ONE_PROCESS = {"vec_env": "dummy", "eval_workers": 0}


def tiny_config(algo: str = "ppo", **overrides) -> TrainConfig:
    base = dict(algo=algo, timesteps=512, n_envs=2, seed=3, eval_freq=256, eval_episodes=1,
                checkpoint_freq=256, hyperparams=TINY[algo],
                env_kwargs={"course_length": 1.5})
    return TrainConfig(**{**base, **overrides})


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac", "recurrent_ppo", "tqc"])
def test_smoke_training_saves_reloads_and_evaluates_deterministically(algo, tmp_path) -> None:
    # PPO, the main job's algorithm, as the main job trains (SubprocVecEnv, evaluations in
    # their own process); the others in one process.
    config = tiny_config(algo) if algo == "ppo" else tiny_config(algo, **ONE_PROCESS)
    summary = train(config, tmp_path / "run")
    run = tmp_path / "run"
    assert summary["timesteps"] == 512
    for name in ("config.json", "model.zip", "vecnormalize.pkl", "best/model.zip",
                 "best/vecnormalize.pkl", "evaluations.json", "summary.json"):
        assert (run / name).is_file(), name
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    saved, record = load_run_config(run)
    assert saved == config
    assert record["versions"]["stable-baselines3"] != "not installed"
    assert record["observation_layout"]["impact_obs"] == "estimated"
    curve = json.loads((run / "evaluations.json").read_text())
    assert [point["timesteps"] for point in curve] == [256, 512]
    first = evaluate_policy(run, "QuadImpact-v0", 2, nominal=False)["policy"]
    again = evaluate_policy(run, "QuadImpact-v0", 2, nominal=False)["policy"]
    assert first == again
    assert all(np.isfinite(e.episode_return) for e in first)
    # The kept "best" policy is the one the held-out evaluation scored: re-running it on the
    # same validation courses gives the recorded figures.
    best = max(curve, key=lambda h: (h["success_rate"], h["distance_m"]))
    assert summary["best_eval"] == best
    rerun = summarise(evaluate_policy(run, config.env_id, config.eval_episodes, which="best",
                                      nominal=False, first_seed=VALIDATION_SEED_BASE)["policy"])
    assert rerun["distance_m"] == pytest.approx(best["distance_m"], abs=1e-9)
    assert rerun["success_rate"] == best["success_rate"]
    # Training moved the policy away from its initialisation.
    trained = SavedPolicy(run, "final").model.policy.state_dict()
    initial = ALGORITHMS[algo](POLICIES.get(algo, "MlpPolicy"), gym.make(config.env_id),
                               seed=config.seed,
                               device="cpu", **config.algo_kwargs()).policy.state_dict()
    assert any(not torch.equal(trained[k], initial[k]) for k in trained if "log_std" not in k)


@pytest.mark.slow
def test_training_is_reproducible_given_a_seed_with_evaluations_in_or_out_of_process(
        tmp_path) -> None:
    config = tiny_config(timesteps=256, eval_freq=128, vec_env="dummy")
    train(config, tmp_path / "a")  # evaluations in their own process (the default)
    train(dataclasses.replace(config, eval_workers=0), tmp_path / "b")  # inline
    curves = [json.loads((tmp_path / r / "evaluations.json").read_text()) for r in "ab"]
    assert [point["timesteps"] for point in curves[0]] == [128, 256]
    assert curves[0] == curves[1]
    assert not list((tmp_path / "a").glob("eval_snapshots/*"))  # each removed once scored
    for name in ("model.zip", "vecnormalize.pkl", "eval.json"):
        assert (tmp_path / "a" / "best" / name).is_file()
    obs = np.random.default_rng(0).normal(size=(5, 59)).astype(np.float32)
    actions = [SavedPolicy(tmp_path / r, "final").model.predict(obs, deterministic=True)[0]
               for r in "ab"]
    np.testing.assert_array_equal(actions[0], actions[1])


@pytest.mark.slow
def test_an_off_policy_run_resumes_with_its_replay_buffer(tmp_path) -> None:
    from stable_baselines3.common.save_util import load_from_pkl

    from agents.factory import replay_buffer_file

    run = tmp_path / "run"
    config = tiny_config("tqc", timesteps=512, eval_freq=512, **ONE_PROCESS)
    train(config, run)
    steps = latest_checkpoint(run)[2]
    # Only the newest checkpoint keeps its buffer: every transition so far, per env, but
    # the current step's (SB3 checkpoints in the step's callback, before storing it).
    assert [p.name for p in (run / "checkpoints").glob("*replay_buffer*")] == [
        replay_buffer_file(run, steps).name]
    assert steps == 512
    assert load_from_pkl(replay_buffer_file(run, steps)).size() == steps // config.n_envs - 1
    train(dataclasses.replace(config, timesteps=768), run, resume=True)
    steps = latest_checkpoint(run)[2]
    # The resumed run went on filling the saved buffer, not an empty one.
    assert steps == 768
    assert load_from_pkl(replay_buffer_file(run, steps)).size() == steps // config.n_envs - 2
    replay_buffer_file(run, steps).unlink()
    saved = (run / "config.json").read_text()
    with pytest.raises(FileNotFoundError, match="replay buffer"):
        train(dataclasses.replace(config, timesteps=1024), run, resume=True)
    assert (run / "config.json").read_text() == saved  # refused before touching the run


@pytest.mark.slow
def test_resume_continues_from_the_newest_checkpoint(tmp_path) -> None:
    config = tiny_config(**ONE_PROCESS)
    train(config, tmp_path / "first")
    assert latest_checkpoint(tmp_path / "first")[2] == 512
    # A moved run resumes in its new folder, TensorBoard logs included.
    run = tmp_path / "run"
    (tmp_path / "first").rename(run)
    longer = dataclasses.replace(config, timesteps=768)
    summary = train(longer, run, resume=True)
    # (SB3 continues the run's TensorBoard folder: a second event file in it.)
    assert len(list((run / "tb").rglob("events.out.tfevents.*"))) == 2
    assert not (tmp_path / "first").exists()
    assert summary["timesteps"] == 768
    curve = json.loads((run / "evaluations.json").read_text())
    assert [point["timesteps"] for point in curve] == [256, 512, 768]
    with pytest.raises(ValueError, match="only --timesteps may change"):
        train(dataclasses.replace(longer, seed=9), run, resume=True)
    with pytest.raises(FileExistsError, match="--resume"):
        train(config, run)


@pytest.mark.slow
def test_a_policy_refuses_an_env_with_another_observation_layout(tmp_path) -> None:
    run = tmp_path / "none"
    train(tiny_config(channel="none", timesteps=256, eval_freq=256, **ONE_PROCESS), run)
    saved = SavedPolicy(run)
    env = gym.make("quadenv:QuadImpact-v0", channel="estimated")
    with pytest.raises(LayoutMismatchError, match=r"the 'none' arm \(47 observations"):
        saved.bind(env)
    env.close()
    matching = saved.make_env()
    assert matching.observation_space.shape == (47,)
    saved.bind(matching)(matching.reset(seed=0)[0])
    matching.close()


@pytest.mark.slow
def test_event_env_run_trains_in_its_arm_and_binds_to_the_arm_it_asks_for(tmp_path) -> None:
    config = tiny_config(env_id="QuadImpactEvents-v0", channel="estimated", curriculum=True,
                         n_envs=1, timesteps=256, eval_freq=256, eval_workers=0)
    run = tmp_path / "events"
    train(config, run)
    saved = SavedPolicy(run, "final")
    assert saved.record["observation_layout"]["impact_obs"] == "estimated"
    assert saved.record["observation_layout"]["size"] == 139
    env = saved.make_env("QuadImpactEventsSteps-v0")
    assert (env.unwrapped.channel, env.unwrapped.curriculum) == ("estimated", False)
    assert env.unwrapped.difficulty == 1.0
    assert run_episode(env, saved.bind(env), 0).distance > 0
    with pytest.raises(ValueError, match="shuffle_channel"):  # no v0 impact blocks to mask
        SavedPolicy(run, "final", mask_impact=True).bind(env)
    env.close()
    # Another arm with the same blocks only on request (the true-channel ablation).
    true_env = saved.make_env(channel="true")
    with pytest.raises(LayoutMismatchError, match="the 'estimated' arm"):
        saved.bind(true_env)
    action = saved.bind(true_env, other_arm=True)(true_env.reset(seed=0)[0])
    assert action.shape == (28,)
    with pytest.raises(LayoutMismatchError):  # 55 observations: no blocks in common
        saved.bind(saved.make_env(channel="blind"), other_arm=True)
    true_env.close()
    # quadimpact-evaluate: the event env's terrains, and the best blind constant beside it.
    from agents import evaluate
    from studies.blind_baseline import run_course

    baseline = tmp_path / "blind.json"
    baseline.write_text(json.dumps({"test": {"steps": {"best blind constant": {
        "candidate": [1.0, 0.0, 1.0]}}}}))
    evaluate.main([str(run), "--episodes", "1", "--envs", "QuadImpactEventsSteps-v0",
                   "--workers", "1", "--out", str(tmp_path / "eval"), "--blind-baseline",
                   str(baseline)])
    rows = json.loads((tmp_path / "eval" / "results.json").read_text())["per_episode"]
    constant = rows["QuadImpactEventsSteps-v0"]["best blind constant"][0]
    direct = run_course("steps", (1.0, 0.0, 1.0), constant["seed"], course_length=1.5)
    assert constant["distance"] == pytest.approx(direct["distance"])
    with pytest.raises(ValueError, match="no best constant for"):  # not in the file
        evaluate.main([str(run), "--envs", "QuadImpactEvents-v0", "--blind-baseline",
                       str(baseline)])


def test_progress_bar_stops_at_its_total() -> None:
    """PPO overshoots the requested steps by up to a rollout; the bar keeps its total."""
    bar = ProgressBarCallback(total=10)
    bar.model = SimpleNamespace(get_env=lambda: SimpleNamespace(num_envs=4))
    bar._on_training_start()
    for _ in range(5):  # 20 steps
        bar._on_step()
    assert (bar.bar.n, bar.bar.total) == (10, 10)
    assert "10/10" in str(bar.bar)
    bar._on_training_end()


def test_config_rejects_bad_options() -> None:
    for kwargs, message in (({"algo": "dqn"}, "algo"), ({"env_id": "Ant-v5"}, "env_id"),
                            ({"channel": "sensor"}, "channel must be one of"),
                            ({"difficulty": 1.5}, "difficulty"), ({"n_envs": 0}, "n_envs"),
                            ({"channel": "sonar"}, "channel must be one of"),
                            ({"channel": "blind"}, "channel must be one of .* on QuadImpact-v0"),
                            ({"env_id": "QuadImpactEvents-v0", "channel": "none"},
                             "channel must be one of .* on QuadImpactEvents-v0"),
                            ({"env_id": "QuadImpactEvents-v0",
                              "env_kwargs": {"curriculum": True}}, "TrainConfig.curriculum")):
        with pytest.raises(ValueError, match=message):
            TrainConfig(**kwargs)


def test_event_env_config_trains_with_its_curriculum_and_evaluates_without() -> None:
    config = TrainConfig(env_id="QuadImpactEvents-v0", channel="true", curriculum=True,
                         curriculum_start=0.4)
    assert config.arm == "true" and config.is_event_env
    mo = {"estimator": "momentum-hybrid"}
    assert config.env_make_kwargs() == {"channel": "true", "difficulty": 0.4,
                                        "control_hz": 500.0, "curriculum": True, **mo}
    assert config.env_make_kwargs(evaluation=True) == {"channel": "true", "difficulty": 1.0,
                                                       "control_hz": 500.0,
                                                       "curriculum": False, **mo}
    v0 = TrainConfig(channel="none", control_hz=1000.0)
    assert v0.arm == "none" and v0.env_make_kwargs(evaluation=True) == {
        "channel": "none", "difficulty": 1.0, "control_hz": 1000.0, **mo}
    assert config.terrain_env_id("steps") == "QuadImpactEventsSteps-v0"
    assert config.terrain_env_id("mixed") == "QuadImpactEvents-v0"
    assert v0.terrain_env_id("obstacles") == "QuadImpactObstacles-v0"
    with pytest.raises(ValueError, match="unknown terrain"):
        v0.terrain_env_id("QuadImpact-v0")


def test_a_run_saved_before_the_rate_was_a_field_loads_at_1_khz() -> None:
    """A policy runs at the rate it was trained at: configs without ``control_hz`` (every
    run before issue 31, the shipped policy's too) were trained at 1 kHz."""
    from agents.config import config_from_record

    old = config_from_record({"env_id": "QuadImpactEvents-v0", "channel": "estimated"})
    assert old.control_hz == 1000.0 and old.env_make_kwargs()["control_hz"] == 1000.0
    assert config_from_record({"control_hz": 500.0}).control_hz == 500.0
    assert TrainConfig().control_hz == 500.0


def test_a_run_saved_before_the_estimator_was_a_field_reads_the_ann_ukf() -> None:
    """A policy reads the estimate it was trained on: configs without ``estimator`` (every
    run before issue 32, the policy shipped until issue 33 too) ran the paper's ANN + UKF."""
    from agents.config import config_from_record

    old = config_from_record({"env_id": "QuadImpactEvents-v0", "channel": "estimated"})
    assert old.estimator == "ann-ukf" and old.env_make_kwargs()["estimator"] == "ann-ukf"
    assert config_from_record({"estimator": "oracle"}).estimator == "oracle"
    archived = REPO / "results" / "study" / "runs" / "estimated-s2"  # shipped until issue 33
    assert "estimator" not in json.loads((archived / "config.json").read_text())["config"]
    assert SavedPolicy(archived).config.estimator == "ann-ukf"
    assert SavedPolicy(REPO / "agents" / "pretrained").config.estimator == "momentum-hybrid"
    with pytest.raises(ValueError, match="TrainConfig.estimator"):
        TrainConfig(env_kwargs={"estimator": "oracle"})


def test_curriculum_ramps_to_the_target() -> None:
    config = TrainConfig(timesteps=1000, curriculum=True, curriculum_start=0.2,
                         difficulty=1.0, curriculum_fraction=0.5)
    assert [config.difficulty_at(t) for t in (0, 250, 500, 1000)] == pytest.approx(
        [0.2, 0.6, 1.0, 1.0])
    flat = dataclasses.replace(config, curriculum=False)
    assert flat.difficulty_at(0) == 1.0


def test_train_rl_help() -> None:
    out = subprocess.run([sys.executable, str(REPO / "train_rl.py"), "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for option in ("--algo", "--env", "--impact-obs", "--difficulty", "--timesteps",
                   "--n-envs", "--seed", "--out", "--resume"):
        assert option in out.stdout
    bad = subprocess.run([sys.executable, str(REPO / "train_rl.py"), "--difficulty", "3"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "difficulty" in bad.stderr


def test_train_cli_leveling_is_on_by_default_in_an_event_env_only(tmp_path) -> None:
    from agents.train_cli import config_from_args, parse_args

    config, _ = config_from_args(parse_args(["--out", str(tmp_path)]))
    assert config.env_kwargs["leveling"] is True
    assert config.env_make_kwargs(evaluation=True)["leveling"] is True
    plain, _ = config_from_args(parse_args(["--no-leveling", "--out", str(tmp_path)]))
    assert "leveling" not in plain.env_kwargs
    v0, _ = config_from_args(parse_args(["--env", "QuadImpact-v0", "--out", str(tmp_path)]))
    assert "leveling" not in v0.env_kwargs and v0.ladder is None
    with pytest.raises(SystemExit, match="--leveling needs an event env"):
        config_from_args(parse_args(["--env", "QuadImpact-v0", "--leveling"]))


def test_the_main_job_is_a_residual_on_the_scripted_rules_in_an_event_env_only(tmp_path) -> None:
    from agents.train_cli import config_from_args, parse_args

    config, run_dir = config_from_args(parse_args([]))
    assert config.env_make_kwargs(evaluation=True)["base_controller"] == "scripted"
    assert config.env_make_kwargs()["base_controller"] == "scripted"  # training envs too
    assert run_dir.name == "ppo-events-estimated-s0"
    alone, _ = config_from_args(parse_args(["--base-controller", "none", "--out", str(tmp_path)]))
    assert "base_controller" not in alone.env_kwargs
    v0, _ = config_from_args(parse_args(["--env", "QuadImpact-v0", "--out", str(tmp_path)]))
    assert "base_controller" not in v0.env_kwargs
    with pytest.raises(SystemExit, match="--base-controller needs an event env"):
        config_from_args(parse_args(["--env", "QuadImpact-v0", "--base-controller", "scripted"]))


def test_train_cli_history_sets_the_event_envs_contact_history_only(tmp_path) -> None:
    from agents.train_cli import config_from_args, parse_args

    config, _ = config_from_args(parse_args(["--history", "8", "--out", str(tmp_path)]))
    assert config.env_make_kwargs()["history"] == 8
    assert config.env_make_kwargs(evaluation=True)["history"] == 8
    default, _ = config_from_args(parse_args(["--out", str(tmp_path)]))
    assert "history" not in default.env_kwargs  # the env's default
    v0, _ = config_from_args(parse_args(["--env", "QuadImpact-v0", "--out", str(tmp_path)]))
    assert "history" not in v0.env_kwargs
    with pytest.raises(SystemExit, match="--history needs an event env"):
        config_from_args(parse_args(["--env", "QuadImpact-v0", "--history", "8"]))
    with pytest.raises(SystemExit, match="--history must be a whole number"):
        config_from_args(parse_args(["--history", "0"]))


def test_the_main_job_trains_on_the_mixed_ladder_and_selects_over_levels(tmp_path) -> None:
    """The event env's training envs climb the ladder from the start level with their
    curriculum; the evaluation env (quadimpact-evaluate) is the env ID's course; model
    selection cycles through the eval levels."""
    from agents.config import DEFAULT_EVAL_LEVELS, DEFAULT_START_LEVEL, config_from_record
    from agents.train_cli import config_from_args, parse_args

    config, _ = config_from_args(parse_args(["--out", str(tmp_path)]))
    assert (config.ladder, config.start_level, config.eval_levels, config.curriculum) == (
        "mixed", DEFAULT_START_LEVEL, DEFAULT_EVAL_LEVELS, True)
    training = config.env_make_kwargs()
    assert (training["ladder"], training["level"], training["curriculum"]) == (
        "mixed", DEFAULT_START_LEVEL, True)
    assert "ladder" not in config.env_make_kwargs(evaluation=True)
    validation = config.validation_env_kwargs()
    assert (validation["ladder"], validation["curriculum"]) == ("mixed", False)
    # A saved config (JSON lists) loads as the same config.
    saved = json.loads(json.dumps(dataclasses.asdict(config)))
    assert config_from_record(saved) == config
    off, _ = config_from_args(parse_args(["--ladder", "none", "--out", str(tmp_path)]))
    assert off.ladder is None and off.eval_levels == () and "ladder" not in off.env_make_kwargs()
    # Without a ladder too: a saved config loads equal (a resumed run checks that).
    assert config_from_record(json.loads(json.dumps(dataclasses.asdict(off)))) == off
    steps, _ = config_from_args(parse_args(["--ladder", "steps", "--start-level", "2",
                                            "--eval-levels", "3", "5", "--out", str(tmp_path)]))
    assert (steps.ladder, steps.start_level, steps.eval_levels) == ("steps", 2, (3, 5))
    with pytest.raises(SystemExit, match="--ladder needs an event env"):
        config_from_args(parse_args(["--env", "QuadImpact-v0", "--ladder", "mixed"]))


@pytest.mark.parametrize(("overrides", "message"), [
    ({"env_id": "QuadImpact-v0", "ladder": "mixed"}, "needs an event env"),
    ({"env_id": "QuadImpactEvents-v0", "eval_levels": (6,)}, "needs a ladder"),
    ({"env_id": "QuadImpactEvents-v0", "ladder": "hills"}, "terrain kind is one of"),
    ({"env_id": "QuadImpactEvents-v0", "ladder": "bars", "start_level": 15}, "0..14"),
    ({"env_id": "QuadImpactEvents-v0", "ladder": "bars", "eval_levels": (6, -1)}, "0..14"),
    ({"env_id": "QuadImpactEvents-v0", "env_kwargs": {"ladder": "bars"}}, "TrainConfig.ladder"),
])
def test_bad_ladder_training_settings_are_refused(overrides, message) -> None:
    with pytest.raises(ValueError, match=message):
        TrainConfig(**overrides)


def test_validation_courses_cycle_through_the_eval_levels() -> None:
    """Course i at eval level i mod n; the summary splits success by level. The nominal
    trot crosses flat ground (level 0) and falls or stalls at the top of the mixed ladder."""
    from agents.rollout import validation_summary
    from quadenv.ladder import TOP_LEVEL

    env = gym.make("quadenv:QuadImpactEvents-v0", channel="blind", ladder="mixed")
    zero = np.zeros(env.action_space.shape)
    summary = validation_summary(env, lambda obs: zero, 2, (0, TOP_LEVEL))
    env.close()
    assert summary["episodes"] == 2
    assert summary["success_by_level"] == {"0": 1.0, str(TOP_LEVEL): 0.0}


@pytest.mark.slow
def test_shipped_policy_beats_the_nominal_gait_and_the_best_blind_constant() -> None:
    """On the first six held-out courses, in its own env family and settings (the leveling
    reflex on; ``studies.ship_ladder``'s pick, ``provenance.json``). Measured when the main
    job's residual on the scripted rules shipped (issue 33; successes of 6, policy /
    nominal / best blind constant, the latter two with the policy's reflex and without its
    base controller): obstacles 6 / 5 / 5; mixed 6 / 2 / 4 and 5.99 / 4.70 / 5.37 m.
    Re-measure these when another policy ships."""
    from agents.config import best_blind_constants
    from agents.policy import SavedPolicy, pretrained_dir

    config = SavedPolicy(pretrained_dir()).config
    blind = best_blind_constants(REPO / "results" / "blind_baseline" / "results.json",
                                 ("obstacles", "mixed"))
    runs = {t: {arm: summarise(episodes) for arm, episodes in evaluate_policy(
                pretrained_dir(), config.terrain_env_id(t), 6, blind_constant=blind[t]
            ).items()} for t in ("obstacles", "mixed")}
    bars, mixed = runs["obstacles"], runs["mixed"]
    assert bars["policy"]["success_rate"] == 1.0
    assert bars["policy"]["success_rate"] > bars["nominal"]["success_rate"]
    for baseline in ("nominal", "best blind constant"):
        assert mixed["policy"]["success_rate"] > mixed[baseline]["success_rate"], mixed
        assert mixed["policy"]["distance_m"] - mixed[baseline]["distance_m"] >= 0.5, mixed


def test_the_nominal_and_blind_rows_take_away_what_the_policy_acts_on() -> None:
    """A residual policy's comparison rows walk the bare gait: no base action, no base
    controller (the shipped policy is a residual on the scripted rules since issue 33)."""
    from agents.evaluate import without_base
    from agents.policy import SavedPolicy, pretrained_dir

    saved = SavedPolicy(pretrained_dir())
    assert saved.config.env_kwargs["base_controller"] == "scripted"
    policy_env = saved.make_env()
    bare_env = saved.make_env(**without_base(saved))
    assert policy_env.unwrapped.base_controller == "scripted"
    assert bare_env.unwrapped.base_controller is None
    assert bare_env.unwrapped._base_action is None
    policy_env.close()
    bare_env.close()


@pytest.mark.slow
def test_evaluate_cli_writes_json_markdown_and_frames(tmp_path) -> None:
    from agents import evaluate
    from agents.policy import SavedPolicy, pretrained_dir

    baseline = tmp_path / "blind.json"
    baseline.write_text(json.dumps({"test": {"flat": {"best blind constant": {
        "candidate": [1.0, 1.0, 0.0]}}}}))
    flat = SavedPolicy(pretrained_dir()).config.terrain_env_id("flat")
    evaluate.main(["--pretrained", "--episodes", "1", "--envs", flat,
                   "--workers", "1", "--out", str(tmp_path), "--blind-baseline", str(baseline)])
    results = json.loads((tmp_path / "results.json").read_text())
    summary = results["summary"][flat]
    assert set(summary) == {"policy", "nominal", "best blind constant"}
    # Long fast steps cross flat ground sooner than the nominal trot.
    assert summary["best blind constant"]["success_rate"] == 1.0
    assert summary["best blind constant"]["time_to_cross_s"] < summary["nominal"][
        "time_to_cross_s"]
    assert summary["nominal"]["success_rate"] == 1.0  # the nominal trot crosses flat ground
    assert f"| {flat} | policy |" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "frames.png").stat().st_size > 10_000
    with pytest.raises(SystemExit):
        evaluate.main([])  # neither a run nor --pretrained


def test_run_configs_saved_with_impact_obs_load_into_channel(tmp_path) -> None:
    """Configs saved before impact_obs became channel hold both keys: a v0 run's impact_obs
    is its channel, an event run's is dropped; the shipped and archived runs load so, with
    no warning, and their saved layouts match the envs they make."""
    import warnings

    for env_id, saved, expected in (("QuadImpact-v0", {"impact_obs": "none"}, "none"),
                                    ("QuadImpactEvents-v0", {"channel": "true"}, "true")):
        run = tmp_path / env_id
        run.mkdir()
        config = {**dataclasses.asdict(TrainConfig(env_id=env_id)), "impact_obs": "estimated",
                  **saved}
        (run / "config.json").write_text(json.dumps({"config": config}))
        loaded, _ = load_run_config(run)
        assert loaded.channel == expected and "impact_obs" not in dataclasses.asdict(loaded)
    runs = [REPO / "agents" / "pretrained",
            *sorted((REPO / "results" / "study" / "runs").glob("*-s*"))]
    assert len(runs) > 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for run in runs:
            config, record = load_run_config(run)
            assert config.channel == record["config"]["channel"]
    from quadenv.observation import DEFAULT_HISTORY, event_observation_layout

    pretrained, record = load_run_config(runs[0])
    assert record["observation_layout"] == event_observation_layout(
        pretrained.channel, pretrained.env_kwargs.get("history", DEFAULT_HISTORY)).signature()


def test_training_runs_the_estimator_its_config_names(tmp_path) -> None:
    """``--estimator``: the name goes into the run's env_kwargs, the training envs and the
    evaluation envs run that estimator, and a bad name is refused before any training."""
    from agents.train_cli import config_from_args, parse_args

    config, _ = config_from_args(parse_args(["--estimator", "oracle", "--out", str(tmp_path)]))
    assert config.estimator == "oracle" and TrainConfig().estimator == "momentum-hybrid"
    # The default by name, at the config's rate (the hybrid's network ships at 500 Hz and
    # 1 kHz; elsewhere the momentum observer alone).
    assert TrainConfig(control_hz=800.0).estimator == "momentum-observer"
    with pytest.raises(SystemExit, match="registered estimator's name"):
        config_from_args(parse_args(["--estimator", "nope", "--out", str(tmp_path)]))
    run = tmp_path / "run"
    tiny = tiny_config(timesteps=128, n_envs=1, eval_freq=128, checkpoint_freq=128,
                       hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
                       env_kwargs={"course_length": 1.5}, estimator="oracle", **ONE_PROCESS)
    train(tiny, run)
    saved, _ = load_run_config(run)
    assert saved.estimator == "oracle"
    env = gym.make(saved.env_id, **saved.env_make_kwargs(evaluation=True))
    assert env.unwrapped.estimator.name == "oracle"
    env.close()
