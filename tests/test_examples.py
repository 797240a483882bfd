"""The examples run: ``examples/ppo_vector.py`` trains on Gymnasium vector envs through
episode ends (NEXT_STEP autoreset), and its GAE masks the autoreset calls."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType

import pytest
import torch

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def ppo() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ppo_vector", EXAMPLES / "ppo_vector.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gae_cuts_at_episode_ends_and_masks_autoreset_calls(ppo: ModuleType) -> None:
    # One env, 6 calls: a, b (terminates), autoreset, c, d (truncated), autoreset.
    rew = torch.tensor([[1.0], [2.0], [0.0], [1.0], [3.0], [0.0]])
    val = torch.tensor([[0.5], [0.4], [9.0], [0.2], [0.1], [0.7]])  # val[5]: V(d's final obs)
    term = torch.tensor([[0.0], [1.0], [0.0], [0.0], [0.0], [0.0]])
    done = torch.tensor([[0.0], [1.0], [0.0], [0.0], [1.0], [0.0]])
    valid = torch.tensor([[1.0], [1.0], [0.0], [1.0], [1.0], [0.0]])
    next_value = torch.tensor([5.0])  # after the last (autoreset) call: never used
    g, lam = 0.9, 0.8
    adv = ppo.advantages(rew, val, term, done, valid, next_value, g, lam)[:, 0]

    d_b = 2.0 - 0.4  # terminated: no bootstrap, and val[2] (9.0) never enters
    d_a = 1.0 + g * 0.4 - 0.5
    d_d = 3.0 + g * 0.7 - 0.1  # truncated: bootstrap from the final observation
    d_c = 1.0 + g * 0.1 - 0.2
    expected = [d_a + g * lam * d_b, d_b, 0.0, d_c + g * lam * d_d, d_d, 0.0]
    assert adv.tolist() == pytest.approx(expected)


def test_ppo_vector_trains_through_episode_ends(ppo: ModuleType) -> None:
    # 3 x 256 calls per env: at least 3 whole episodes of at most 200 steps in each.
    num_envs, num_steps, updates, seed = 2, 256, 3, 3
    summary = ppo.main([
        "--num-envs", str(num_envs), "--num-steps", str(num_steps),
        "--total-steps", str(num_envs * num_steps * updates), "--max-episode-steps", "200",
        "--update-epochs", "4", "--seed", str(seed), "--vectorization-mode", "sync",
    ])
    assert summary["env_steps"] == num_envs * num_steps * updates
    assert summary["updates"] == updates
    assert min(summary["episodes_per_env"]) >= 2, summary["episodes_per_env"]
    assert summary["episodes"] == sum(summary["episodes_per_env"])
    assert 0 < summary["mean_length"] <= 200
    assert math.isfinite(summary["mean_return"])
    # The autoreset calls are left out of the update.
    assert summary["transitions"] < num_envs * num_steps
    assert set(summary["losses"]) == {"policy", "value", "entropy", "approx_kl"}
    assert all(math.isfinite(v) for v in summary["losses"].values()), summary["losses"]

    trained = summary["agent"]
    torch.manual_seed(seed)  # the script builds its agent right after seeding torch
    fresh = ppo.Agent(trained.actor[0].in_features, trained.log_std.numel())
    for (name, p0), p1 in zip(fresh.named_parameters(), trained.parameters(), strict=True):
        assert p0.shape == p1.shape, name
    start = torch.nn.utils.parameters_to_vector(fresh.parameters()).detach()
    end = torch.nn.utils.parameters_to_vector(trained.parameters()).detach()
    assert not torch.allclose(start, end)
    assert summary["param_change"] == pytest.approx(float((end - start).norm()), rel=1e-5)
