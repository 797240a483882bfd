"""The algorithm pilots' rule (pure) and their scoring of real runs at a step budget."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.config import TrainConfig
from agents.policy import SavedPolicy
from agents.rollout import VALIDATION_SEED_BASE
from agents.training import train
from studies.pilots import choose, pilot_runs, policy_at, run_pilots, score


def test_a_pilot_replaces_ppo_only_when_its_paired_interval_is_above_zero() -> None:
    rng = np.random.default_rng(0)
    ppo = (rng.random(100) < 0.5).astype(float)
    better = np.maximum(ppo, (rng.random(100) < 0.5))  # wins every course PPO wins, and more
    noisy = np.roll(ppo, 1)  # the same rate on other courses: no clear difference
    kept, differences = choose({"ppo": ppo, "tqc": better, "recurrent_ppo": noisy})
    assert kept == "tqc"
    assert differences["tqc"][1] > 0
    assert differences["recurrent_ppo"][1] < 0 < differences["recurrent_ppo"][2]
    assert choose({"ppo": ppo, "recurrent_ppo": noisy})[0] == "ppo"
    assert choose({"ppo": better, "tqc": ppo})[0] == "ppo"  # worse never wins
    with pytest.raises(ValueError, match="against PPO"):
        choose({"tqc": better})
    with pytest.raises(ValueError, match="same courses"):
        choose({"ppo": ppo, "tqc": better[:50]})


@pytest.mark.slow
def test_pilots_score_each_algorithm_at_the_same_budget_on_validation_courses(tmp_path) -> None:
    tiny = {"env_id": "QuadImpactEvents-v0", "channel": "estimated", "timesteps": 256,
            "n_envs": 1, "eval_freq": 128, "eval_episodes": 1, "checkpoint_freq": 128,
            "hyperparams": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
            "env_kwargs": {"course_length": 1.5},
            "eval_workers": 0}  # inline: a worker process costs more than these tiny runs
    train(TrainConfig(**tiny), tmp_path / "ppo-run")
    train(TrainConfig(algo="recurrent_ppo", **tiny),
          tmp_path / "runs" / "recurrent_ppo-estimated-s0")
    runs = pilot_runs(tmp_path / "runs", tmp_path / "ppo-run")
    assert set(runs) == {"ppo", "recurrent_ppo"}
    assert set(pilot_runs(tmp_path / "runs", tmp_path / "ppo-run", algos=("tqc",))) == {"ppo"}
    assert policy_at(runs["ppo"], 128) == 128  # a checkpoint
    assert policy_at(runs["ppo"], 256) in (256, "final")
    with pytest.raises(FileNotFoundError, match="no policy at 300 env steps"):
        policy_at(runs["ppo"], 300)
    report = run_pilots(runs, 128, episodes=2, out=tmp_path / "out", workers=1)
    assert set(report["algorithms"]) == {"ppo", "recurrent_ppo"}
    for algo, entry in report["algorithms"].items():
        first = VALIDATION_SEED_BASE
        assert [r["seed"] for r in entry["rows"]] == [first, first + 1]
        assert entry["rows"] == score(str(runs[algo]), 128, 2)  # reproducible
        assert entry["training_steps_per_s"] > 0  # two rollouts logged: one rate
    # The policy at the budget is the checkpoint there, not the final one.
    at_budget, final = (SavedPolicy(runs["ppo"], which).model.policy.state_dict()
                        for which in (128, "final"))
    assert any(not torch.equal(at_budget[k], final[k]) for k in final)
    assert report["kept"] in ("ppo", "recurrent_ppo")
    assert report["algorithms"]["ppo"]["success_minus_ppo"] is None
    saved = json.loads((tmp_path / "out" / "results.json").read_text())
    assert saved["kept"] == report["kept"]
    assert "| recurrent_ppo |" in (tmp_path / "out" / "results.md").read_text()
    assert (tmp_path / "out" / "curves.png").stat().st_size > 5_000
