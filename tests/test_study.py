"""The arms study end to end on tiny budgets (local processes and a Ray cluster), its
resumption, and its statistics on known answers."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

from studies.arms.design import ARMS, BASELINE_ENV_KWARGS, study_configs
from studies.arms.run import run_study, status_markdown, study_status
from studies.stats import DESIGNS, arm_interval, arm_means, compare

# Evaluations inline (eval_workers=0): a worker process per run would import torch and SB3
# again, which costs more than the tiny run itself. (tests/test_agents.py covers the worker.)
TINY = {"hyperparams": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
        "env_kwargs": {"course_length": 1.5}, "eval_workers": 0}
TERRAINS = ("steps", "mixed")


def tiny_configs(seeds: int = 1):
    return study_configs(seeds=seeds, timesteps=256, eval_freq=128, eval_episodes=1,
                         checkpoint_freq=128, **TINY)


@pytest.fixture
def blind_baseline(tmp_path) -> Path:
    """A blind-baseline results file naming a constant per terrain."""
    path = tmp_path / "blind.json"
    path.write_text(json.dumps({"test": {t: {"best blind constant": {"candidate": c}}
                                         for t, c in (("steps", [1.0, 0.0, 1.0]),
                                                      ("mixed", [0.5, 0.0, 1.0]))}}))
    return path


def tiny_study(tmp_path, blind_baseline, **kwargs):
    return run_study(tiny_configs(), tmp_path / "runs", tmp_path / "out", test_episodes=2,
                     terrains=TERRAINS, blind_baseline=blind_baseline, **kwargs)


def check_outputs(out: Path, runs_dir: Path, payload: dict) -> None:
    runs = payload["runs"]
    assert sorted(r["config"]["channel"] for r in runs) == sorted(ARMS)
    for terrain in TERRAINS:
        table = payload["table"][terrain]
        assert {"nominal gait", "best blind constant", *ARMS,
                "estimated, shuffled channel", "estimated, shuffled features",
                "estimated, true channel swapped in"} == set(table)
        for row in table.values():
            for metric in ("success", "falls"):
                assert 0 <= row[metric]["low"] <= row[metric]["mean"] <= row[metric]["high"] <= 1
        assert set(payload["tests"][terrain]) >= {"estimated - blind", "estimated - true"}
    # Every run is scored on the final policy on the same test courses.
    for run in runs:
        steps = [point["timesteps"] for point in run["curve"]]
        assert steps == sorted(steps) and steps[-1] == run["train"]["timesteps"]
    # Every arm, variant and baseline on the same mixed courses.
    scored = [*runs_dir.glob("*/test/*__mixed.json"), *runs_dir.glob("baselines/*__mixed.json")]
    assert len(scored) == 4 + 3 + 2
    assert {json.dumps([r["seed"] for r in json.loads(p.read_text())["rows"]])
            for p in scored} == {json.dumps([1_010_000, 1_010_001])}
    # ... of the runs' length (1.5 m; the default course is 6 m).
    assert max(r["distance"] for p in scored for r in json.loads(p.read_text())["rows"]) < 2.0
    # results.json alone reproduces the table: every course's outcome is in it.
    saved = json.loads((out / "results.json").read_text())
    for run in saved["runs"]:
        rows = run["test"]["policy"]["mixed"]
        if run["config"]["channel"] in ("blind", "estimated"):  # one seed: the arm's mean
            assert saved["table"]["mixed"][run["config"]["channel"]]["success"]["mean"] == \
                pytest.approx(np.mean([r["success"] for r in rows]))
    for baseline in saved["baselines"]:
        assert saved["table"][baseline["terrain"]][baseline["name"]]["falls"]["mean"] == \
            pytest.approx(np.mean([r["fall"] for r in baseline["rows"]]))
    assert set(payload["targets"]) == {"estimated beats blind on mixed",
                                       "estimated falls on steps",
                                       "shuffling loses half the gain"}
    markdown = (out / "results.md").read_text()
    assert "Primary test, declared before the runs" in markdown
    assert "| estimated - blind (one-sided) |" in markdown
    assert (out / "learning_curves.png").stat().st_size > 5000


@pytest.mark.slow
def test_study_runs_resumes_and_reports_as_local_processes(tmp_path, blind_baseline,
                                                           capsys) -> None:
    archive = tmp_path / "archive"
    payload = tiny_study(tmp_path, blind_baseline, workers=2, archive=archive)
    check_outputs(tmp_path / "out", tmp_path / "runs", payload)
    runs = tmp_path / "runs"
    # Every scored run, with its final policy, and the baselines are in the archive: a
    # study whose run folders are gone reports the same from it, training nothing.
    assert sorted(p.name for p in archive.iterdir()) == sorted(
        ["baselines", *(r["name"] for r in payload["runs"])])
    assert all((archive / r["name"] / "model.zip").is_file() for r in payload["runs"])
    restored = run_study(tiny_configs(), tmp_path / "fresh", tmp_path / "restored",
                         test_episodes=2, terrains=TERRAINS, blind_baseline=blind_baseline,
                         report_only=True, archive=archive)
    assert (restored["table"], restored["tests"]) == (payload["table"], payload["tests"])
    assert restored["timings"]["runs"] == payload["timings"]["runs"]
    assert restored["frame_strip"] == payload["frame_strip"]
    # From the report alone: the same table, without policies (so no frame strip).
    from studies.arms.archive import recover

    layouts = {json.loads((runs / r["name"] / "config.json").read_text())["config"]["channel"]:
               json.loads((runs / r["name"] / "config.json").read_text())["observation_layout"]
               for r in payload["runs"]}
    recover(tmp_path / "out" / "results.json", layouts, tmp_path / "recovered-archive")
    recovered = run_study(tiny_configs(), tmp_path / "recovered-runs", tmp_path / "recovered",
                          test_episodes=2, terrains=TERRAINS, blind_baseline=blind_baseline,
                          report_only=True, archive=tmp_path / "recovered-archive")
    assert (recovered["table"], recovered["tests"]) == (payload["table"], payload["tests"])
    assert recovered["timings"]["runs"] == payload["timings"]["runs"]
    assert recovered["frame_strip"] is None
    # A finished run is neither trained nor scored again.
    finished = runs / "blind-s0" / "summary.json"
    scored = runs / "blind-s0" / "test" / "policy__mixed.json"
    before = finished.stat().st_mtime_ns, scored.stat().st_mtime_ns
    # A run killed after a checkpoint continues from it: drop its end, keep the checkpoint.
    killed = runs / "estimated-s0"
    for name in ("summary.json", "model.zip", "vecnormalize.pkl"):
        (killed / name).unlink()
    shutil.rmtree(killed / "test")
    for ckpt in (killed / "checkpoints").glob("*256_steps*"):
        ckpt.unlink()
    # ... even from the archive, on another machine: its folder gone, restored from there.
    from studies.arms.archive import archive_run, restore

    archive_run(killed, tmp_path / "unfinished-archive")
    shutil.rmtree(killed)
    assert restore(runs, tmp_path / "unfinished-archive") == ["estimated-s0"]
    status = {r["run"]: r for r in study_status(tiny_configs(), runs, 2, TERRAINS)}
    assert (status["estimated-s0"]["state"], status["estimated-s0"]["steps"]) == ("training", 128)
    assert status["blind-s0"]["state"] == "scored" and status["blind-s0"]["steps_per_s"] > 0
    assert "3 of 4 runs scored; 128 env steps to train: ~" in status_markdown(
        list(status.values()), workers=2)
    again = tiny_study(tmp_path, blind_baseline, workers=2)
    assert (finished.stat().st_mtime_ns, scored.stat().st_mtime_ns) == before
    resumed = next(r for r in again["runs"] if r["name"] == "estimated-s0")
    assert resumed["train"]["timesteps"] == 256
    assert [p["timesteps"] for p in resumed["curve"]] == [128, 256]
    # Its training time counts both processes: the killed one's rollouts, then the resumed.
    assert [(s["first_step"], s["last_step"]) for s in resumed["train_segments"]] == [
        (128, 256), (256, 256)]
    assert again["timings"]["runs"]["estimated-s0"]["segments"] == 2
    assert again["timings"]["train_steps_per_s"] > 0
    # --report collects the finished runs and trains nothing.
    shutil.rmtree(runs / "true-s0" / "test")
    assert {r["run"]: r["state"] for r in study_status(tiny_configs(), runs, 2, TERRAINS)}[
        "true-s0"] == "trained"
    report = run_study(tiny_configs(), runs, tmp_path / "report", test_episodes=2,
                       terrains=TERRAINS, blind_baseline=blind_baseline, report_only=True)
    assert sorted(r["name"] for r in report["runs"]) == ["blind-s0", "currents-s0",
                                                         "estimated-s0"]
    assert not (runs / "true-s0" / "test").exists()
    # The command line's --report: an empty study reports no runs.
    from studies.arms.run import main

    main(["--seeds", "1", "--test-episodes", "2", "--terrains", *TERRAINS, "--runs",
          str(tmp_path / "empty"), "--out", str(tmp_path / "empty-report"),
          "--blind-baseline", str(blind_baseline), "--report"])
    empty = json.loads((tmp_path / "empty-report" / "results.json").read_text())
    assert empty["runs"] == [] and empty["planned_runs"] == 4
    capsys.readouterr()
    main(["--seeds", "1", "--runs", str(tmp_path / "empty"), "--out",
          str(tmp_path / "empty-report"), "--blind-baseline", str(blind_baseline), "--status"])
    assert "| blind-s0 | not started | 0 of 1,000,000 |" in capsys.readouterr().out
    assert empty["design"]["env_kwargs"]["base_action"] == [0.5, 0.0, 1.0]  # mixed's best
    # More steps for a finished run: it trains on from its last checkpoint and is rescored.
    longer = study_configs(seeds=1, timesteps=384, arms=["blind"], eval_freq=128,
                           eval_episodes=1, checkpoint_freq=128, **TINY)
    extended = run_study(longer, runs, tmp_path / "longer", test_episodes=2, terrains=TERRAINS,
                         blind_baseline=blind_baseline, workers=1)["runs"][0]
    assert extended["train"]["timesteps"] == 384
    assert [p["timesteps"] for p in extended["curve"]] == [128, 256, 384]
    assert json.loads(scored.read_text())["timesteps"] == 384
    # Its curve has points in both of the last two fifths (256, 384): the flatness check.
    assert "| blind | 1 |" in (tmp_path / "longer" / "results.md").read_text().split(
        "Have the learning curves flattened?")[1]
    # A run folder of another design is refused, not mixed in (here: residual policies).
    with pytest.raises(ValueError, match="another design"):
        run_study(study_configs(seeds=1, timesteps=384, arms=["blind"], eval_freq=128,
                                eval_episodes=1, checkpoint_freq=128, base_action=[0.5, 0, 1],
                                **TINY), runs, tmp_path / "other", test_episodes=2,
                  terrains=TERRAINS, blind_baseline=blind_baseline, workers=1)


def test_training_time_sums_every_process_that_trained_the_run(tmp_path) -> None:
    from torch.utils.tensorboard import SummaryWriter

    from studies.common import median_rate, training_segments

    def process(steps_and_times: list[tuple[int, float]], tags=("time/fps",)) -> None:
        writer = SummaryWriter(str(tmp_path / "tb" / "run_1"))  # a new file per process
        for step, wall_time in steps_and_times:
            for tag in tags:
                writer.add_scalar(tag, 100.0, step, walltime=wall_time)
        writer.close()

    # 2048 steps per rollout: 20 s each, one paused for 500 s.
    process([(2048, 1000.0), (4096, 1020.0), (6144, 1040.0), (8192, 1560.0)])
    process([(0, 1600.0)], tags=("curriculum/difficulty",))  # killed before a rollout
    process([(6144, 2000.0), (8192, 2016.0)])  # resumed from its checkpoint
    process([(8192, 3000.0)])  # resumed again, then killed after one rollout
    assert training_segments(tmp_path) == [
        {"first_step": 2048, "last_step": 8192, "seconds": 560.0, "steps_per_s": 102.4},
        {"first_step": 6144, "last_step": 8192, "seconds": 16.0, "steps_per_s": 128.0},
        {"first_step": 8192, "last_step": 8192, "seconds": 0.0, "steps_per_s": None}]
    assert training_segments(tmp_path / "never-trained") == []
    segments = training_segments(tmp_path)
    assert median_rate(segments) == pytest.approx(115.2)  # the two with a rate
    assert median_rate(segments, up_to_step=4096) == pytest.approx(102.4)
    assert median_rate(segments[2:]) is None


# ---------------------------------------------------------------- statistics, known answers


def test_interval_of_identical_seeds_and_courses_is_a_point() -> None:
    rng = np.random.default_rng(0)
    for design, arms in (("crossed", [np.ones(10), np.ones(10)]),
                         ("nested", [np.ones(10), np.ones(7)])):
        interval = arm_interval(arms, rng, design=design)
        assert (interval.mean, interval.low, interval.high) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("design", DESIGNS)
def test_bootstrap_sees_the_spread_between_seeds(design) -> None:
    """Two arms with the same pooled courses: the one whose seeds disagree is less sure."""
    rng = np.random.default_rng(1)
    agree = [np.r_[np.ones(50), np.zeros(50)]] * 4
    disagree = [np.ones(100), np.zeros(100), np.ones(100), np.zeros(100)]
    spread_agree = arm_means(agree, rng, design=design).std()
    spread_disagree = arm_means(disagree, rng, design=design).std()
    assert spread_disagree > 4 * spread_agree
    # The mean over seeds is unbiased: replicates centre on it.
    assert arm_means(disagree, rng, design=design).mean() == pytest.approx(0.5, abs=0.02)


def test_nested_bootstrap_resamples_a_seed_drawn_twice_afresh() -> None:
    """One seed: the nested replicate's spread is the courses' (p(1-p)/n), whatever the
    draw; with 5 copies of it, drawn with repeats, it is that over 5 (the copies' course
    draws independent), not inflated by reusing one resample for every copy."""
    rng = np.random.default_rng(5)
    courses = (np.arange(100) < 40).astype(float)  # p = 0.4, 100 courses
    expected = np.sqrt(0.4 * 0.6 / 100)
    one = arm_means([courses], rng, resamples=40_000, design="nested").std()
    five = arm_means([courses] * 5, rng, resamples=40_000, design="nested").std()
    assert one == pytest.approx(expected, rel=0.03)
    assert five == pytest.approx(expected / np.sqrt(5), rel=0.05)


def test_crossed_bootstrap_cancels_shared_course_luck() -> None:
    """Two arms on the same courses, b = a on every course but 10 where a succeeds and b
    fails: the crossed interval of a - b is tight around +0.1, the nested one is not."""
    rng = np.random.default_rng(6)
    a = [(rng.random(100) < 0.5).astype(float) for _ in range(3)]
    for x in a:
        x[:3] = 1.0
    b = [x.copy() for x in a]
    for x in b:
        x[:3] = 0.0  # b fails the first 3 courses, which a passes: a - b = 0.03 exactly
    crossed = compare(a, b, rng, design="crossed", paired=True)
    nested = compare(a, b, rng, design="nested", paired=True)
    width = crossed.interval.high - crossed.interval.low
    assert crossed.difference == pytest.approx(0.03)
    assert crossed.interval.low >= 0.0 and width < 0.09  # only the 3 courses' draws vary
    assert nested.interval.high - nested.interval.low > 2 * width
    with pytest.raises(ValueError, match="same courses"):
        compare([np.ones(5)], [np.ones(4)], rng)


def test_comparison_matches_scipy_t_tests_and_orders_the_bootstrap_p() -> None:
    rng = np.random.default_rng(2)
    a = [rng.random(40) < p for p in (0.7, 0.75, 0.8, 0.72, 0.78)]
    b = [rng.random(40) < p for p in (0.4, 0.5, 0.45, 0.42, 0.48)]
    result = compare(a, b, rng, alternative="greater")
    means_a, means_b = [x.mean() for x in a], [x.mean() for x in b]
    expected = stats.ttest_ind(means_a, means_b, equal_var=False, alternative="greater")
    assert result.t_test == "Welch" and result.t_p == pytest.approx(expected.pvalue)
    assert result.difference == pytest.approx(np.mean(means_a) - np.mean(means_b))
    assert result.interval.low < result.difference < result.interval.high
    assert result.bootstrap_p < 0.01 and result.t_p < 0.01
    reverse = compare(b, a, rng, alternative="greater")
    assert reverse.bootstrap_p > 0.99 and reverse.t_p > 0.99
    # "less" is the other side: b below a is what it tests.
    less = compare(b, a, rng, alternative="less")
    assert less.bootstrap_p < 0.01 and less.t_p < 0.01
    both = compare(a, b, rng, alternative="two-sided")
    assert both.t_p == pytest.approx(2 * expected.pvalue) and both.bootstrap_p < 0.02
    paired = compare(a, b, rng, alternative="greater", paired=True)
    assert paired.t_test == "paired" and paired.t_p == pytest.approx(
        stats.ttest_rel(means_a, means_b, alternative="greater").pvalue)


def test_comparison_with_one_seed_has_no_p() -> None:
    """One seed a side: the seeds' spread is unseen, so neither test says anything."""
    rng = np.random.default_rng(3)
    one_seed = compare([np.ones(5)], [np.zeros(5)], rng)
    assert one_seed.t_p is None and one_seed.bootstrap_p is None
    assert one_seed.difference == 1.0


def test_statistics_refuse_empty_or_non_finite_outcomes() -> None:
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match="at least one seed"):
        arm_interval([], rng)
    with pytest.raises(ValueError, match="at least one course"):
        arm_interval([np.array([])], rng)
    with pytest.raises(ValueError, match="finite"):
        compare([np.array([np.nan])], [np.ones(2)], rng)
    with pytest.raises(ValueError, match="alternative"):
        compare([np.ones(2)], [np.ones(2)], rng, alternative="above")
    with pytest.raises(ValueError, match="paired"):
        compare([np.ones(2)] * 2, [np.ones(2)] * 3, rng, paired=True)


# ---------------------------------------------------------------- Ray


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster(tmp_path, monkeypatch):
    """A local Ray head node started for the test (token authentication, as Ray >= 2.61
    requires), stopped afterwards; the test process gets the token to connect."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    port = _free_port()
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
            "RAY_USAGE_STATS_ENABLED": "0"}
    for key, value in auth.items():
        monkeypatch.setenv(key, value)
    env = {**os.environ, **auth}
    # Ray's socket paths must stay under 107 bytes: pytest's tmp_path is too deep.
    temp_dir = tempfile.mkdtemp(prefix="qi-ray-")
    start = subprocess.run(
        [str(ray_cli), "start", "--head", "--port", str(port), "--num-cpus", "2",
         "--include-dashboard", "false", "--object-store-memory", str(200 * 2**20),
         "--temp-dir", temp_dir],
        capture_output=True, text=True, timeout=180, env=env)
    assert start.returncode == 0, start.stderr
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120,
                       env=env)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_study_runs_as_ray_tasks_on_an_existing_cluster(ray_cluster, tmp_path,
                                                         blind_baseline) -> None:
    import ray

    payload = tiny_study(tmp_path, blind_baseline, ray_address=ray_cluster)
    check_outputs(tmp_path / "out", tmp_path / "runs", payload)
    assert ray.is_initialized()
    assert ray.cluster_resources().get("CPU") == 2.0


def test_frame_strip_finds_a_bar_hit_and_draws_the_reaction(tmp_path) -> None:
    import gymnasium as gym

    from agents.rollout import TEST_SEED_BASE, episode_steps, zero_policy
    from studies.arms.figures import bar_hits, draw_strip, find_collision

    env = gym.make("quadenv:QuadImpactEventsObstacles-v0", channel="true",
                   render_mode="rgb_array", render_width=96, render_height=72)
    found = find_collision(env, zero_policy(env.action_space),
                           range(TEST_SEED_BASE, TEST_SEED_BASE + 3), before=2, after=3)
    assert found is not None, "the nominal gait hits no bar on 3 obstacle courses"
    steps = [s for s, _ in found["frames"]]
    assert steps == list(range(steps[0], steps[0] + len(steps))) and len(steps) == 6
    assert steps[2] == found["hit_step"]
    hit = next(force for s, _, force, _ in found["trace"] if s == found["hit_step"])
    assert hit[found["leg"]] > 1.0  # the leg does touch something at the hit
    # With the true channel the gait detects real hits; the strip shows a detected one.
    assert found["detected_step"] is not None
    assert found["detected_step"] - found["hit_step"] in (-1, 0, 1, 2)
    assert all(e["seed"] in range(TEST_SEED_BASE, TEST_SEED_BASE + 3)
               for e in found["events"])
    draw_strip(found, 0.025, "test", tmp_path / "strip.png")
    assert (tmp_path / "strip.png").stat().st_size > 5000
    # Nothing to hit on flat ground, even where a leg presses the ground hard.
    env.close()
    flat = gym.make("quadenv:QuadImpactEventsFlat-v0", channel="true")
    episode = episode_steps(flat, zero_policy(flat.action_space), TEST_SEED_BASE)
    for _ in zip(range(40), episode, strict=False):
        assert not bar_hits(flat).any()
    flat.close()


def test_a_hit_is_detected_only_within_its_window() -> None:
    from studies.arms.figures import DETECTION_WINDOW, detect_hits

    assert DETECTION_WINDOW == (1, 2)  # the windows below are written for it
    touching = np.zeros((12, 4), dtype=bool)
    counted = np.zeros((12, 4), dtype=bool)
    touching[2:5, 0] = True   # leg 0 touches from step 3 to 5: one hit, at step 3
    counted[1, 0] = True      # step 2, one before: detected there
    touching[6, 1] = True     # leg 1 at step 7
    counted[9, 1] = True      # step 10: three after, too late
    counted[6, 2] = True      # a count on another leg does not detect it
    touching[8:10, 3] = True  # leg 3 at step 9, again at step 12
    touching[11, 3] = True
    counted[10, 3] = True     # step 11: two after the first, one before the second
    assert detect_hits(touching, counted) == [
        {"leg": 0, "step": 3, "detected_step": 2},
        {"leg": 1, "step": 7, "detected_step": None},
        {"leg": 3, "step": 9, "detected_step": 11},
        {"leg": 3, "step": 12, "detected_step": 11}]
    assert detect_hits(np.zeros((0, 4), bool), np.zeros((0, 4), bool)) == []
    touching[0, 2] = counted[0, 2] = True  # touching from step 1, not cut at the start
    assert detect_hits(touching, counted)[0] == {"leg": 2, "step": 1, "detected_step": 1}


def test_curve_rise_tells_a_rising_arm_from_a_flat_one() -> None:
    from studies.arms.report import curve_rise

    steps = range(100, 1001, 100)

    def run(arm: str, seed: int, success) -> dict:
        # Evaluations land a step after their boundary, the final one a few steps after
        # the last: each counts at its boundary, the final one in place of the last.
        curve = [{"timesteps": t + 1, "success_rate": success(t, seed)} for t in steps]
        curve.append({"timesteps": 1003, "success_rate": success(1000, seed)})
        return {"config": {"channel": arm, "eval_freq": 100}, "curve": curve}

    rng = np.random.default_rng(0)
    noise = rng.uniform(-0.05, 0.05, size=(5, 1001))
    results = ([run("estimated", s, lambda t, s: t / 1000 + noise[s, t]) for s in range(5)]
               + [run("blind", s, lambda t, s: 0.5 + noise[s, t]) for s in range(5)]
               + [run("currents", s, lambda t, s: 1.0 - t / 1000 + noise[s, t])
                  for s in range(5)])
    rise = curve_rise(results, timesteps=1000)
    # Last 200 steps (900, 1000) against the 200 before (700, 800).
    assert rise["estimated"]["points"] == [[2] * 5, [2] * 5]
    assert rise["estimated"]["rise"] == pytest.approx(0.2, abs=0.05)
    assert rise["estimated"]["verdict"] == "still rising"
    assert rise["blind"]["verdict"] == "flat" and abs(rise["blind"]["rise"]) < 0.05
    assert rise["currents"]["verdict"] == "falling"
    assert "true" not in rise  # no runs
    assert curve_rise(results, timesteps=10_000) == {}  # no points in either window


def test_fall_reasons_pool_seeds_and_name_rows_as_the_table_does() -> None:
    """Runs pooled over seeds, baselines included unless their rows predate the reason."""
    from studies.arms.report import fall_reasons

    def row(fall: str | None) -> dict:
        return {"success": float(fall is None), "fall": float(fall is not None),
                "distance": 1.0, "fall_reason": fall}

    results = [
        {"name": "estimated-s0", "config": {"channel": "estimated"},
         "test": {"policy": {"steps": [row("tilt"), row(None), row("tilt"), row(None)]},
                  "shuffled_channel": {"steps": [row("body_low")] * 4}}},
        {"name": "estimated-s1", "config": {"channel": "estimated"},
         "test": {"policy": {"steps": [row("body_low"), row(None), row(None), row(None)]},
                  "shuffled_channel": {"steps": [row("tilt")] * 4}}},
        {"name": "blind-s0", "config": {"channel": "blind"},
         "test": {"policy": {"mixed": [row(None)] * 2}}},
    ]
    baselines = [{"name": "nominal gait", "terrain": "steps", "rows": [row("tilt"), row(None)]},
                 {"name": "old cache", "terrain": "steps",  # rows from before fall_reason
                  "rows": [{"success": 0.0, "fall": 1.0, "distance": 1.0}]}]
    reasons = fall_reasons(results, baselines)
    assert reasons["steps"] == {
        "nominal gait": {"courses": 2, "falls": 0.5, "tilt": 0.5},
        "estimated": {"courses": 8, "falls": 3 / 8, "body_low": 1 / 8, "tilt": 2 / 8},
        "estimated, shuffled_channel": {"courses": 8, "falls": 1.0, "body_low": 0.5,
                                        "tilt": 0.5}}
    assert list(reasons["steps"])[0] == "nominal gait"  # baselines first, as in the table
    assert reasons["mixed"] == {"blind": {"courses": 2, "falls": 0.0}}


def test_adding_a_row_leaves_every_other_interval_as_it_was() -> None:
    from studies.arms.report import comparisons, summary_table

    rng = np.random.default_rng(3)

    def row(p: float, arm: str) -> dict:
        return {key: [(rng.random(20) < p).astype(float) for _ in range(3)]
                for key in ("success", "fall", "distance")} | {
                    "runs": [f"{arm}-s{k}" for k in range(3)]}

    rows = {"mixed": {"blind": row(0.3, "blind"), "estimated": row(0.5, "estimated")}}
    table, tests = summary_table(rows), comparisons(rows)
    more = {"steps": {"blind": row(0.4, "blind"), "estimated": row(0.6, "estimated"),
                      "true": row(0.6, "true")},
            "mixed": {"true": row(0.55, "true"), **rows["mixed"]}}
    table2, tests2 = summary_table(more), comparisons(more)
    assert table2["mixed"]["estimated"] == table["mixed"]["estimated"]
    assert tests2["mixed"]["estimated - blind"] == tests["mixed"]["estimated - blind"]
    assert "estimated - true" in tests2["mixed"]
    assert summary_table(rows) == table  # and the same inputs give the same figures


def test_a_baseline_cache_from_before_fall_reason_is_scored_again(tmp_path) -> None:
    """A cached baseline is reused only if every row has the study's row keys."""
    from studies.arms.design import cache_file
    from studies.arms.run import baseline_task
    from studies.common import ROW_KEYS

    stale = {"name": "nominal gait", "terrain": "flat", "candidate": [0.0, 0.0, 0.0],
             "episodes": 1, "course_length": 1.5,
             "rows": [{"seed": 0, "success": 0.0, "fall": 0.0, "distance": -9.0}]}
    path = cache_file(tmp_path, "nominal gait", "flat")
    path.write_text(json.dumps(stale))
    fresh = baseline_task("nominal gait", [0.0, 0.0, 0.0], "flat", 1, str(tmp_path), 1.5)
    (row,) = fresh["rows"]
    assert set(row) == set(ROW_KEYS) and row["distance"] > 0.5  # walked, not the stale -9
    assert json.loads(path.read_text()) == fresh
    path.write_text(json.dumps({**fresh, "marker": 1}))  # complete now: reused as it is
    assert baseline_task("nominal gait", [0.0, 0.0, 0.0], "flat", 1, str(tmp_path),
                         1.5)["marker"] == 1


def test_a_bootstrap_p_of_no_resample_reads_as_below_one_in_the_resamples() -> None:
    from studies.arms.report import _p_boot
    from studies.stats import BOOTSTRAP_RESAMPLES

    assert _p_boot(0.0) == f"< {1 / BOOTSTRAP_RESAMPLES:g}" == "< 0.0001"
    assert _p_boot(0.0345) == "0.0345" and _p_boot(None) == "-"


def test_comparisons_pair_an_ablation_with_its_runs_and_count_fewer_falls_as_better() -> None:
    from studies.arms.report import comparisons

    rng = np.random.default_rng(7)

    def row(success: float, falls: float, arm: str) -> dict:
        return {"success": [(rng.random(100) < success + 0.02 * k).astype(float)
                            for k in range(4)],
                "fall": [(rng.random(100) < falls - 0.02 * k).astype(float) for k in range(4)],
                "distance": [np.ones(100)] * 4, "runs": [f"{arm}-s{k}" for k in range(4)]}

    rows = {"mixed": {"blind": row(0.3, 0.7, "blind"),
                      "estimated": row(0.6, 0.3, "estimated"),
                      "estimated, shuffled channel": row(0.1, 0.9, "estimated")}}
    tests = comparisons(rows)["mixed"]
    against_blind = tests["estimated - blind"]
    assert against_blind["success"]["t_test"] == "Welch"
    assert against_blind["success"]["alternative"] == "greater"
    assert against_blind["falls"]["alternative"] == "less"  # fewer falls is the claim
    assert against_blind["falls"]["difference"] < 0 and against_blind["falls"]["t_p"] < 0.01
    assert against_blind["falls"]["bootstrap_p"] < 0.01
    ablation = tests["estimated - estimated, shuffled channel"]
    assert ablation["success"]["t_test"] == ablation["falls"]["t_test"] == "paired"


def test_rows_on_other_courses_are_refused() -> None:
    from studies.arms.report import rows_of

    def result(name: str, first_course: int) -> dict:
        rows = [{"seed": first_course + i, "success": 1.0, "fall": 0.0, "distance": 1.0}
                for i in range(3)]
        return {"name": name, "config": {"channel": name.split("-")[0]},
                "test": {"policy": {"mixed": rows}}}

    same = rows_of([result("blind-s0", 10), result("estimated-s0", 10)], [], ["mixed"])
    assert same["mixed"]["estimated"]["runs"] == ["estimated-s0"]
    with pytest.raises(ValueError, match="did not walk the courses"):
        rows_of([result("blind-s0", 10), result("estimated-s0", 11)], [], ["mixed"])


def test_a_study_whose_env_kwargs_would_change_the_courses_is_refused(tmp_path) -> None:
    configs = study_configs(seeds=1, timesteps=256, eval_freq=128, eval_episodes=1,
                            hyperparams=TINY["hyperparams"],
                            env_kwargs={"course_length": 1.5, "difficulty": 0.5})
    with pytest.raises(ValueError, match=r"\['difficulty'\] are not passed to the baselines"):
        run_study(configs, tmp_path / "runs", tmp_path / "out", test_episodes=1,
                  terrains=("mixed",), ablation_terrains=())
    assert not (tmp_path / "runs").exists()


def test_a_cached_score_of_other_courses_is_not_fresh(tmp_path) -> None:
    from agents.rollout import TEST_SEED_BASE
    from studies.arms.design import cached_score

    path = tmp_path / "policy__mixed.json"

    def write(first: int) -> None:
        path.write_text(json.dumps({"episodes": 2, "timesteps": 256, "rows": [
            {"seed": first + i, "success": 1.0, "fall": 0.0, "distance": 1.0,
             "fall_reason": None} for i in range(2)]}))

    write(TEST_SEED_BASE)
    assert cached_score(path, 2, 256) is not None
    assert cached_score(path, 2, 512) is None  # the run trained on since
    write(TEST_SEED_BASE + 1)  # other courses
    assert cached_score(path, 2, 256) is None
    # An ablation's score counts only under the overrides ABLATIONS has for it now.
    write(TEST_SEED_BASE)
    cached = json.loads(path.read_text())
    for overrides, fresh in (({"shuffle_channel": True}, True), ({"channel": "true"}, False)):
        path.write_text(json.dumps({**cached, "overrides": overrides}))
        assert (cached_score(path, 2, 256, "shuffled channel") is not None) == fresh
    assert cached_score(path, 2, 256, "policy") is None  # "policy" has no overrides


def test_the_report_names_runs_trained_past_their_budget() -> None:
    from studies.arms.report import _trained

    design = {"hyperparams": {"n_steps": 128}, "n_envs": 1}
    on_plan = {"timesteps": 1000, "design": design, "trained_steps": [1000, 1100]}
    assert _trained(on_plan) == ""  # within the rollout that crossed the budget
    extended = {**on_plan, "trained_steps": [1100, 2000]}
    assert _trained(extended) == " (trained: 1,100-2,000)"


@pytest.mark.slow
def test_the_tests_reject_a_true_null_at_about_their_level() -> None:
    """300 simulated studies with no difference between the arms: 5 seeds a side (seed
    spread about 0.1 in success), the same 100 courses of varied difficulty for every run.
    The one-sided bootstrap p and Welch's p fall below 0.05 in about 5 % of them (a
    bootstrap of courses alone, blind to the seeds' spread, rejects far more often)."""
    rng = np.random.default_rng(0)
    rejected = np.zeros(2)
    studies = 300
    def arm(difficulty: np.ndarray) -> list[np.ndarray]:
        return [(rng.random(100) < 1 / (1 + np.exp(-(difficulty + rng.normal(0, 0.5)))))
                .astype(float) for _ in range(5)]

    for _ in range(studies):
        difficulty = rng.normal(0.0, 1.0, 100)  # a course's logit, shared by every run
        result = compare(arm(difficulty), arm(difficulty), rng, alternative="greater",
                         resamples=3000)
        rejected += [result.bootstrap_p < 0.05, result.t_p < 0.05]
    rate = rejected / studies
    assert np.all((0.015 < rate) & (rate < 0.095)), rate


def test_a_study_runs_every_arm_on_the_estimator_it_names() -> None:
    """``quadimpact-study --estimator NAME``: every run's env (and so its training and test
    envs) runs that estimator."""
    configs = study_configs(seeds=1, timesteps=256, eval_freq=128, eval_episodes=1,
                            estimator="oracle")
    assert {c.estimator for c in configs} == {"oracle"} and not BASELINE_ENV_KWARGS & {
        key for c in configs for key in c.env_kwargs if key == "estimator"}
    config = next(c for c in configs if c.channel == "estimated")
    env = gym.make(config.env_id, **config.env_make_kwargs(evaluation=True))
    assert env.unwrapped.estimator.name == "oracle"
    env.close()
