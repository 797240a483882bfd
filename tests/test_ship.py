"""The shipped policy: the study's estimated arm's best-validation seed, or the best candidate
on the ladder's validation courses, installed whole."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.policy import SavedPolicy
from studies.arms.design import study_configs
from studies.arms.run import run_study
from studies.ship import best_seed, install, seed_runs, ship

TERRAINS = ("mixed",)


def rows(successes, distances):
    return [{"seed": i, "success": s, "fall": 1.0 - s, "distance": d}
            for i, (s, d) in enumerate(zip(successes, distances, strict=True))]


def test_best_seed_is_the_best_success_then_distance_then_the_lower_seed() -> None:
    assert best_seed({"estimated-s0": rows([1, 0], [5, 1]),
                      "estimated-s1": rows([1, 1], [2, 2])}) == "estimated-s1"
    assert best_seed({"estimated-s0": rows([1, 0], [5, 1]),
                      "estimated-s1": rows([0, 1], [1, 4])}) == "estimated-s0"
    assert best_seed({"estimated-s0": rows([1], [3]),
                      "estimated-s1": rows([1], [3])}) == "estimated-s0"


def test_a_failed_install_leaves_the_old_policy(tmp_path) -> None:
    dest = tmp_path / "pretrained"
    dest.mkdir()
    (dest / "model.zip").write_bytes(b"old")
    incomplete = tmp_path / "run"
    incomplete.mkdir()
    (incomplete / "model.zip").write_bytes(b"new")  # no vecnormalize.pkl, no config.json
    with pytest.raises(FileNotFoundError):
        install(incomplete, dest, {})
    assert [p.name for p in dest.iterdir()] == ["model.zip"]
    assert (dest / "model.zip").read_bytes() == b"old"
    # A swap cut between its renames (the old policy moved aside, the new one not in yet)
    # is undone before the next install, not thrown away.
    dest.rename(tmp_path / "pretrained.old")
    with pytest.raises(FileNotFoundError):
        install(incomplete, dest, {})
    assert (dest / "model.zip").read_bytes() == b"old"


@pytest.mark.slow
def test_ship_installs_the_best_validation_seed_with_its_test_scores(tmp_path) -> None:
    baseline = tmp_path / "blind.json"
    baseline.write_text(json.dumps({"test": {"mixed": {"best blind constant":
                                                       {"candidate": [0.5, 0.0, 1.0]}}}}))
    configs = study_configs(seeds=2, timesteps=128, arms=["estimated"], eval_freq=128,
                            eval_episodes=1, checkpoint_freq=128,
                            hyperparams={"n_steps": 64, "batch_size": 32, "n_epochs": 1},
                            env_kwargs={"course_length": 1.5}, eval_workers=0)
    runs = tmp_path / "runs"
    run_study(configs, runs, tmp_path / "study", test_episodes=2, terrains=TERRAINS,
              ablation_terrains=(), blind_baseline=baseline, workers=2)
    # An unfinished seed is refused before anything is installed.
    dest = tmp_path / "pretrained"
    with pytest.raises(FileNotFoundError, match="estimated-s2"):
        ship(runs, seeds=3, episodes=2, dest=dest, out=tmp_path / "out", terrains=TERRAINS,
             test_episodes=2)
    # Scored on other courses than these: not the study's scores.
    with pytest.raises(FileNotFoundError, match="estimated-s0, estimated-s1 .* on 3 test"):
        ship(runs, seeds=2, episodes=2, dest=dest, out=tmp_path / "out", terrains=TERRAINS,
             test_episodes=3)
    assert not dest.exists()

    payload = ship(runs, seeds=2, episodes=3, dest=dest, out=tmp_path / "out", workers=2,
                   terrains=TERRAINS, test_episodes=2)
    assert payload["shipped"] == best_seed(payload["validation_rows"])
    assert all(len(r) == 3 for r in payload["validation_rows"].values())
    # Validation courses, not test courses.
    assert all(r["seed"] < 1_010_000 for r_ in payload["validation_rows"].values() for r in r_)
    shipped = runs / payload["shipped"]
    for name in ("model.zip", "vecnormalize.pkl", "config.json"):
        assert (dest / name).read_bytes() == (shipped / name).read_bytes()
    assert json.loads((dest / "provenance.json").read_text())["shipped"] == payload["shipped"]
    # The test scores are the study's own, beside the baselines on the same courses.
    study_rows = json.loads((shipped / "test" / "policy__mixed.json").read_text())["rows"]
    test = payload["test"]["mixed"]
    assert test["courses"] == 2
    assert test["rows"]["policy"]["success"][0] == pytest.approx(
        np.mean([r["success"] for r in study_rows]))
    assert set(test["policy minus"]) == {"nominal gait", "best blind constant"}
    assert (tmp_path / "out" / "results.md").read_text().count("(shipped)") == 1
    # The installed folder is a policy: it loads and acts in the env it names.
    policy = SavedPolicy(dest)
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    action = policy.bind(env)(obs)
    assert env.action_space.contains(action)
    env.close()
    # Shipping again replaces it whole, with no staging folder left behind.
    ship(runs, seeds=1, episodes=1, dest=dest, out=tmp_path / "out", workers=1,
         terrains=TERRAINS, test_episodes=2)
    # A seed scored without its policy (recovered from a report) is named, not a candidate.
    for name in ("model.zip", "vecnormalize.pkl"):
        (runs / "estimated-s1" / name).unlink()
    partial = ship(runs, seeds=2, episodes=1, dest=tmp_path / "partial", out=tmp_path / "p",
                   workers=1, terrains=TERRAINS, test_episodes=2)
    assert (partial["shipped"], partial["without_policy"]) == ("estimated-s0", ["estimated-s1"])
    assert list(partial["validation"]) == ["estimated-s0"]
    assert "Not candidates: estimated-s1" in (tmp_path / "p" / "results.md").read_text()
    (runs / "estimated-s0" / "model.zip").unlink()
    with pytest.raises(FileNotFoundError, match="no seed .* has its final policy"):
        ship(runs, seeds=2, episodes=1, dest=tmp_path / "none", out=tmp_path / "n",
             terrains=TERRAINS, test_episodes=2)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("pretrained")) == [
        "pretrained"]
    # A test score of an earlier policy than the run's final one (the run trained on since)
    # does not count as scored.
    score = runs / "estimated-s1" / "test" / "policy__mixed.json"
    stale = json.loads(score.read_text())
    score.write_text(json.dumps({**stale, "timesteps": stale["timesteps"] - 64}))
    with pytest.raises(FileNotFoundError, match="estimated-s1"):
        seed_runs(runs, 2, TERRAINS, 2)


def test_ship_cli_refuses_bad_counts_and_an_unfinished_study(tmp_path) -> None:
    from studies.ship import main

    with pytest.raises(SystemExit):
        main(["--seeds", "0"])
    with pytest.raises(FileNotFoundError, match="estimated-s0, estimated-s1 in .* not trained"):
        main(["--runs", str(tmp_path), "--seeds", "2", "--dest", str(tmp_path / "dest")])
    assert not (tmp_path / "dest").exists()


def test_the_ladder_ships_the_best_candidate_on_fresh_validation_courses(tmp_path) -> None:
    """Two real policies on the ladder's validation courses (flat level 0, and level 14
    that neither crosses): the better ships into ``--dest`` with its provenance; the
    report names both; with the shipped one best, nothing changes."""
    import shutil

    from agents.policy import pretrained_dir
    from studies import ship_ladder

    repo = pretrained_dir().parents[1]
    shipped = tmp_path / "pretrained"
    shutil.copytree(pretrained_dir(), shipped)
    other = tmp_path / "runs" / "estimated-s3"
    shutil.copytree(repo / "results" / "study" / "runs" / "estimated-s3", other)
    out = tmp_path / "out"
    ship_ladder.main(["--candidates", str(shipped), str(other), "--levels", "0", "14",
                      "--episodes", "2", "--workers", "1", "--dest", str(shipped),
                      "--out", str(out)])
    payload = json.loads((out / "results.json").read_text())
    validation = payload["validation"]
    assert set(validation) == {shipped.as_posix(), other.as_posix()}
    for name, rows_ in payload["rows"].items():
        assert [r["level"] for r in rows_] == [0, 14]
        assert [r["seed"] for r in rows_] == [1_000_100, 1_000_101]  # fresh courses
        assert validation[name]["success_by_level"]["0"] == rows_[0]["success"]
    best = max(validation, key=lambda n: (validation[n]["success"], validation[n]["distance"]))
    assert payload["shipped"] == best
    provenance = json.loads((shipped / "provenance.json").read_text())
    if best == other.as_posix():
        assert provenance["shipped"] == best
        assert (shipped / "model.zip").read_bytes() == (other / "model.zip").read_bytes()
    else:
        assert payload["unchanged"] and provenance == json.loads(
            (pretrained_dir() / "provenance.json").read_text())
    assert "(shipped)" in (out / "results.md").read_text()


def test_the_ladder_comparison_without_install_leaves_the_shipped_policy(tmp_path) -> None:
    """``--no-install``: the best candidate is named, and ``--dest`` is left byte for
    byte."""
    import shutil

    from agents.policy import pretrained_dir
    from studies import ship_ladder

    repo = pretrained_dir().parents[1]
    shipped = tmp_path / "pretrained"
    shutil.copytree(pretrained_dir(), shipped)
    before = {f.name: f.read_bytes() for f in shipped.iterdir() if f.is_file()}
    other = tmp_path / "runs" / "estimated-s3"
    shutil.copytree(repo / "results" / "study" / "runs" / "estimated-s3", other)
    out = tmp_path / "out"
    # One candidate, not the shipped policy: it is the best, and would be installed.
    ship_ladder.main(["--candidates", str(other), "--levels", "14", "--episodes", "1",
                      "--workers", "1", "--dest", str(shipped), "--out", str(out),
                      "--no-install"])
    payload = json.loads((out / "results.json").read_text())
    assert {f.name: f.read_bytes() for f in shipped.iterdir() if f.is_file()} == before
    assert payload["shipped"] == other.as_posix()
    assert not payload["unchanged"] and not payload["installed"]
    text = (out / "results.md").read_text()
    assert "not installed" in text and f"{other.as_posix()} (best)" in text
