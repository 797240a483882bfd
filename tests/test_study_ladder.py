"""The arms study's ladder design (issue 33): its configs and preregistration, the exact
tests on levels reached, and a tiny study end to end (trained, scored per level, reported,
resumed without retraining or rescoring)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from agents.config import TrainConfig
from studies.arms.design import (
    ABLATIONS,
    ARMS,
    LADDER_ABLATIONS,
    LADDER_AMENDMENTS,
    LADDER_ARMS,
    LADDER_DEFAULTS,
    LADDER_PRIMARY_HYPOTHESIS,
    LADDER_SECONDARY,
    LADDER_TARGETS,
    PRIMARY_HYPOTHESIS,
    STUDY_DEFAULTS,
    ladder_configs,
    ladder_variants,
    study_configs,
)
from studies.stats import compare_levels, permutation_p, run_levels, sign_flip_p

BASE = [0.5, 0.0, 1.0]
TINY = {"hyperparams": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
        "env_kwargs": {"course_length": 1.5}, "eval_workers": 0}
LEVELS = [0, 14]


def test_the_ladder_design_trains_every_arm_with_the_reflex_on_the_ladder() -> None:
    d = LADDER_DEFAULTS
    configs = ladder_configs(d["seeds"], d["timesteps"], "mixed", LADDER_ARMS, d["eval_freq"],
                             d["eval_episodes"], d["checkpoint_freq"], base_action=BASE)
    assert (d["seeds"], d["timesteps"], d["test_episodes"]) == (5, 2_000_000, 20)
    assert list(d["levels"]) == list(range(15))
    assert (d["runs"], d["out"]) == ("runs/study_ladder", "results/study_ladder")
    assert len(configs) == 15 and {c.channel for c in configs} == {"blind", "estimated", "true"}
    assert [c.channel for c in configs[:3]] == ["estimated", "blind", "true"]  # seed by seed
    for c in configs:
        assert c.env_id == "QuadImpactEvents-v0" and c.ladder == "mixed" and c.curriculum
        assert c.env_kwargs == {"leveling": True, "base_action": BASE}
        assert (c.timesteps, c.n_envs, c.algo) == (2_000_000, 1, "ppo")
        assert c.eval_levels == (6, 7, 8, 9, 10)  # the main job's validation levels
    # The training env is on the ladder from the start level, its level moved by the env.
    kwargs = configs[0].env_make_kwargs()
    assert (kwargs["ladder"], kwargs["level"], kwargs["curriculum"], kwargs["leveling"]) == (
        "mixed", configs[0].start_level, True, True)
    assert ladder_variants("blind", ["mixed-0"]) == [("policy", "mixed-0")]
    assert ladder_variants("estimated", ["mixed-0"]) == [
        ("policy", "mixed-0"), ("shuffled channel", "mixed-0"),
        ("true channel swapped in", "mixed-0")]
    assert set(LADDER_ABLATIONS) <= set(ABLATIONS)


def test_the_first_design_is_unchanged() -> None:
    assert ARMS == ("blind", "currents", "estimated", "true")
    assert STUDY_DEFAULTS == {"seeds": 5, "timesteps": 1_000_000, "eval_freq": 50_000,
                              "eval_episodes": 10, "checkpoint_freq": 50_000,
                              "test_episodes": 100}
    assert PRIMARY_HYPOTHESIS["test"] == "Welch's t-test on the seed means"
    configs = study_configs(5, 1_000_000, ARMS, 50_000, 10, 50_000, base_action=BASE)
    assert configs[0] == TrainConfig(
        env_id="QuadImpactEvents-v0", channel="estimated", seed=0, curriculum=True,
        timesteps=1_000_000, n_envs=1, eval_freq=50_000, eval_episodes=10,
        checkpoint_freq=50_000, env_kwargs={"base_action": BASE})
    assert all(c.ladder is None and "leveling" not in c.env_kwargs for c in configs)


def test_the_ladder_hypothesis_is_declared_in_full() -> None:
    h = LADDER_PRIMARY_HYPOTHESIS
    assert (h["a"], h["b"], h["kind"], h["metric"], h["threshold"]) == (
        "estimated", "blind", "mixed", "level reached", 0.5)
    assert (h["alternative"], h["alpha"]) == ("greater", 0.05)
    assert "permutation" in h["test"] and "Welch" in h["check"]
    assert ("estimated", "true", "two-sided") in LADDER_SECONDARY
    assert ("estimated", "best blind + reflex", "greater") in LADDER_SECONDARY
    assert ("estimated", "strongest blind", "greater") in LADDER_SECONDARY
    assert {("estimated", f"estimated, {a}") for a in LADDER_ABLATIONS} <= {
        (a, b) for a, b, _ in LADDER_SECONDARY}
    assert LADDER_TARGETS == {"min_level_gain": 2, "over": "strongest blind",
                              "alpha": 0.05, "max_level_gap_to_true": 1}
    # Every change after the runs began says when, what, why, and that nothing was scored.
    for amendment in LADDER_AMENDMENTS:
        assert amendment["runs_scored"] == 0 and amendment["change"] and amendment["why"]


def test_the_strongest_blind_row_is_the_best_blind_baseline_at_each_level() -> None:
    from studies.arms.ladder_report import add_strongest_blind
    from studies.arms.ladder_score import BLIND_BASELINES

    def row(name: str, outcomes: list[float]) -> dict:
        return {"success": [np.array(outcomes)], "runs": [name]}

    wins = {"mixed-6": "shipped constant + reflex", "mixed-8": "best blind + reflex"}
    rows = {label: {name: row(name, [1.0, 1.0] if name == winner else [1.0, 0.0])
                    for name in (*BLIND_BASELINES, "nominal gait")}
            for label, winner in wins.items()}
    rows["mixed-10"] = {name: row(name, [0.0, 0.0]) for name in BLIND_BASELINES}
    taken = add_strongest_blind(rows, list(rows))
    # A tie goes to the first blind baseline.
    assert taken == {**wins, "mixed-10": BLIND_BASELINES[0]}
    for label, name in taken.items():
        assert rows[label]["strongest blind"]["success"] is rows[label][name]["success"]
        assert rows[label]["strongest blind"]["runs"] == ["strongest blind"]
    # Without every blind baseline at every level there is no strongest row.
    for label in rows:
        del rows[label]["strongest blind"]
    del rows["mixed-8"]["shipped constant"]
    assert add_strongest_blind(rows, list(rows)) is None
    assert not any("strongest blind" in by_name for by_name in rows.values())


def _run(level: int, courses: int = 4) -> np.ndarray:
    """(15, courses) outcomes of a run that crosses every level up to ``level``."""
    outcome = np.zeros((15, courses))
    outcome[:level + 1] = 1.0
    return outcome


def test_the_exact_level_tests_match_their_known_answers() -> None:
    levels = list(range(15))
    rng = np.random.default_rng(0)
    # 5 + 5 seeds: the exact permutation test enumerates the 252 splits.
    a, b = [7, 8, 8, 9, 10], [6, 6, 6, 7, 6]
    assert permutation_p(a, b, "greater") == pytest.approx(2 / 252)  # (a itself, and 7<->7)
    exact = stats.permutation_test((a, b), lambda x, y, axis: x.mean(axis) - y.mean(axis),
                                   n_resamples=np.inf, alternative="greater")
    assert permutation_p(a, b, "greater") == pytest.approx(exact.pvalue)
    assert permutation_p([3], [3], "greater") == 1.0  # ties: no evidence
    assert sign_flip_p([1, 2, 3, 4, 5], "greater") == pytest.approx(1 / 32)
    assert sign_flip_p([0, 0, 0], "two-sided") == 1.0
    result = compare_levels([_run(k) for k in a], [_run(k) for k in b], levels, rng,
                            "greater")
    assert result.levels_a == tuple(a) and result.difference == pytest.approx(2.2)
    assert result.test == "permutation" and result.p == pytest.approx(2 / 252)
    assert result.welch_p == pytest.approx(stats.ttest_ind(a, b, equal_var=False,
                                                           alternative="greater").pvalue)
    # No course varies, so every bootstrap replicate is a redraw of the seeds alone.
    assert 1.0 <= result.interval.low < 2.2 < result.interval.high <= 3.4
    assert run_levels([np.zeros((15, 4))], levels).tolist() == [-1]  # nothing reached
    # Against a baseline (one row): the sign-flip test of the seeds' levels minus its level.
    against = compare_levels([_run(k) for k in a], [_run(6)], levels, rng, "greater",
                             baseline=True)
    assert against.test == "sign-flip, against a baseline"
    assert against.p == pytest.approx(sign_flip_p(np.array(a) - 6, "greater")) == 1 / 32
    # An ablation of the same runs: paired.
    paired = compare_levels([_run(k) for k in a], [_run(k - 2) for k in a], levels, rng,
                            "greater", paired=True)
    assert paired.test == "sign-flip, paired" and paired.difference == 2.0
    assert (paired.interval.low, paired.interval.high) == pytest.approx((2.0, 2.0))


@pytest.fixture
def picks(tmp_path) -> Path:
    """A quadimpact-ladder-blind results file with a reflex pick at level 14 only."""
    from estimator.fileio import write_results

    write_results(tmp_path / "picks", {"picks": {"mixed/14/reflex": [0.9, 0.1, 1.0] * 4,
                                                 "mixed/14/plain": [0.0] * 12}}, "")
    return tmp_path / "picks"


def test_a_tiny_ladder_study_reports_and_resumes(tmp_path, picks, capsys) -> None:
    from studies.arms.run import main, run_ladder_study

    configs = ladder_configs(1, 256, "mixed", ["blind", "estimated"], eval_freq=128,
                             eval_episodes=1, checkpoint_freq=128, base_action=BASE, **TINY)
    runs, archive = tmp_path / "runs", tmp_path / "archive"

    def study(out: str, plan=configs, **kwargs) -> dict:
        return run_ladder_study(plan, runs, tmp_path / out, test_episodes=2, levels=LEVELS,
                                workers=1, blind_picks=picks, archive=archive, **kwargs)

    payload = study("out")
    out = tmp_path / "out"
    assert (payload["planned_runs"], payload["finished_runs"]) == (2, 2)
    # Every run and baseline walked the same two courses at each level.
    for label in ("mixed-0", "mixed-14"):
        assert set(payload["table"][label]) == {
            "nominal gait", "best blind + reflex", "shipped constant + reflex", "blind pick",
            "shipped constant", "strongest blind", "blind", "estimated",
            "estimated, shuffled channel", "estimated, true channel swapped in"}
    scored = sorted(p.name for p in (runs / "estimated-s0" / "test").glob("*.json"))
    assert scored == sorted(f"{v}__mixed-{k}.json" for v in (
        "policy", "shuffled_channel", "true_channel_swapped_in") for k in LEVELS)
    rows = json.loads((runs / "blind-s0" / "test" / "policy__mixed-14.json").read_text())
    assert [r["seed"] for r in rows["rows"]] == [1_010_000, 1_010_001] and rows["level"] == 14
    # The baseline acts the searched pick where there is one, the shipped constant elsewhere.
    candidates = {(b["name"], b["level"]): (b["candidate"], b["searched_pick"])
                  for b in payload["baselines"]}
    assert candidates["best blind + reflex", 14] == ([0.9, 0.1, 1.0] * 4, True)
    assert candidates["blind pick", 14] == ([0.0] * 12, True)
    for name in ("best blind + reflex", "blind pick", "shipped constant + reflex",
                 "shipped constant"):
        assert candidates[name, 0] == (BASE, False)
    for name in ("shipped constant + reflex", "shipped constant"):
        assert candidates[name, 14] == (BASE, False)
    # The strongest blind row is the best blind row at each level.
    for label, name in payload["strongest_blind"].items():
        assert payload["table"][label]["strongest blind"] == payload["table"][label][name]
    # A run's level reached is the highest scored level with success >= 0.5 on its courses.
    for run in payload["runs"]:
        success = {k: np.mean([r["success"] for r in run["test"]["policy"][f"mixed-{k}"]])
                   for k in LEVELS}
        expected = max([k for k in LEVELS if success[k] >= 0.5], default=-1)
        assert payload["levels_reached"][run["config"]["channel"]]["levels"] == [expected]
    # The primary test, from those levels: one seed a side, so exact but powerless.
    primary = payload["primary_result"]
    assert primary["computed"] and primary["test"] == "permutation"
    assert primary["levels_a"] == payload["levels_reached"]["estimated"]["levels"]
    assert primary["levels_b"] == payload["levels_reached"]["blind"]["levels"]
    assert primary["p"] in (0.5, 1.0) and not primary["supported"]
    assert set(payload["tests"]) == {"estimated - blind", "estimated - best blind + reflex",
                                     "estimated - strongest blind",
                                     "estimated - estimated, shuffled channel",
                                     "estimated - estimated, true channel swapped in"}
    assert "estimated at least 2 levels above strongest blind" in payload["targets"]
    text = (out / "results.md").read_text()
    assert "**2 of 2 planned runs finished**" in text
    assert "Primary test, declared before the runs" in text and "| estimated - blind" in text
    assert (out / "ladder.png").stat().st_size > 5000
    assert sorted(p.name for p in archive.iterdir()) == ["baselines", "blind-s0",
                                                         "estimated-s0"]
    # Again: nothing is trained or scored a second time, and the report is the same.
    files = [*runs.glob("*/summary.json"), *runs.glob("*/test/*.json"),
             *runs.glob("baselines/*.json")]
    before = {p: p.stat().st_mtime_ns for p in files}
    again = study("again")
    assert {p: p.stat().st_mtime_ns for p in files} == before
    assert (again["levels_reached"], again["tests"]) == (payload["levels_reached"],
                                                         payload["tests"])
    # A plan of more seeds, reported early, says how much of it is finished.
    bigger = ladder_configs(2, 256, "mixed", ["blind", "estimated"], eval_freq=128,
                            eval_episodes=1, checkpoint_freq=128, base_action=BASE, **TINY)
    # A run in training shows its validation so far, apart from the finished runs' figures.
    (runs / "blind-s1").mkdir()
    (runs / "blind-s1" / "evaluations.json").write_text(json.dumps(
        [{"timesteps": 129, "success_rate": 0.25}, {"timesteps": 130, "success_rate": 1.0}]))
    partial = study("partial", plan=bigger, report_only=True)
    assert (partial["planned_runs"], partial["finished_runs"]) == (4, 2)
    assert "on 2 of the 4 planned runs" in partial["primary_result"]["verdict"]
    text = (tmp_path / "partial" / "results.md").read_text()
    assert "**2 of 4 planned runs finished** (estimated 1 of 2, blind 1 of 2); the study " \
        "is unfinished" in text
    assert [(t["name"], t["steps"]) for t in partial["training_runs"]] == [("blind-s1", 130)]
    assert "| blind-s1 | 130 of 256 | 0.25, 1.00 | 1.00 |" in text
    assert partial["levels_reached"] == payload["levels_reached"]
    # --status of the ladder design: the plan's size, read from the folders.
    capsys.readouterr()
    main(["--ladder", "mixed", "--seeds", "2", "--arms", "blind", "estimated", "--timesteps",
          "256", "--eval-freq", "128", "--eval-episodes", "1", "--checkpoint-freq", "128",
          "--levels", *map(str, LEVELS), "--test-episodes", "2", "--runs", str(runs),
          "--out", str(tmp_path / "status"), "--status"])
    status = capsys.readouterr().out
    assert "2 of 4 runs scored" in status  # (its runs' design differs: 1.5 m courses)


def test_the_command_line_selects_the_design_and_its_defaults(tmp_path, capsys) -> None:
    from studies.arms.run import main

    main(["--ladder", "mixed", "--runs", str(tmp_path / "runs"), "--out",
          str(tmp_path / "out"), "--status"])
    status = capsys.readouterr().out
    assert "| estimated-s0 | not started | 0 of 2,000,000 |" in status
    assert "| true-s4 |" in status and "currents" not in status
    assert "0 of 15 runs scored; 30,000,000 env steps to train" in status
    main(["--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--status"])
    status = capsys.readouterr().out  # the first design, as it was
    assert "| currents-s4 | not started | 0 of 1,000,000 |" in status
    assert "0 of 20 runs scored; 20,000,000 env steps to train" in status
    for bad in (["--levels", "3"], ["--ladder", "mixed", "--levels", "15"],
                ["--ladder", "mixed", "--terrains", "steps"], ["--ladder", "lava"]):
        with pytest.raises(SystemExit):
            main([*bad, "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"),
                  "--status"])
