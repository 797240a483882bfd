"""RLlib drives the env: one PPO training iteration (new API stack, torch) on two env runners
of two vectorised envs each, sampling across many episode ends.

Needs the rllib extra, in its own environment (ray[rllib] pins gymnasium 1.2.2):
``pip install -c constraints-rllib.txt -e ".[dev,rllib]"``. Without it the module is skipped,
unless QUADIMPACT_REQUIRE_RLLIB=1 is set (as .ci/run does): then a missing RLlib fails.
"""

from __future__ import annotations

import math
import os
import secrets
import shutil
import tempfile

import pytest

REQUIRE_ENV = "QUADIMPACT_REQUIRE_RLLIB"

if os.environ.get(REQUIRE_ENV) == "1":
    try:
        import ray.rllib  # noqa: F401
    except ImportError as exc:
        pytest.fail(f"{REQUIRE_ENV}=1 but ray.rllib does not import ({exc!r}); install with "
                    f"pip install -c constraints-rllib.txt -e \".[dev,rllib]\"", pytrace=False)
else:
    pytest.importorskip("ray.rllib", exc_type=ImportError,
                        reason="needs the rllib extra (constraints-rllib.txt)")

import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402

pytestmark = pytest.mark.rllib

# Steps: short enough that every env ends several episodes in one batch. Random actions (the
# untrained policy) make the robot fall before this in some episodes, so the envs of one
# runner end their episodes on different steps: a sub-env that has just auto-reset is stacked
# with one in mid-episode, where a changing info shape broke the vector env.
MAX_EPISODE_STEPS = 60  # 1.44 s at 500 Hz: falls under random actions come before it
N_RUNNERS = 2
ENVS_PER_RUNNER = 2
TRAIN_BATCH = 720  # 180 steps per sub-env: >= 3 episode ends each


@pytest.fixture
def local_ray(monkeypatch):
    """A local Ray instance for the test process, with token authentication as Ray 2.61
    clusters use (the token given here, so none is generated into the home folder)."""
    for key, value in {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
                       "RAY_USAGE_STATS_ENABLED": "0"}.items():
        monkeypatch.setenv(key, value)
    # Ray's socket paths must stay under 107 bytes: pytest's tmp_path is too deep.
    temp_dir = tempfile.mkdtemp(prefix="qi-rllib-")
    # One CPU for the driver (which also hosts the learner) and one per env runner.
    ray.init(num_cpus=N_RUNNERS + 1, include_dashboard=False, _temp_dir=temp_dir,
             object_store_memory=200 * 2**20)
    try:
        yield
    finally:
        ray.shutdown()
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_ppo_iteration_on_two_env_runners_crosses_episode_ends(local_ray) -> None:
    config = (
        PPOConfig()
        .environment("quadenv:QuadImpact-v0",
                     env_config={"max_episode_steps": MAX_EPISODE_STEPS, "course_length": 1.5})
        .framework("torch")
        .env_runners(num_env_runners=N_RUNNERS, num_envs_per_env_runner=ENVS_PER_RUNNER)
        .training(train_batch_size_per_learner=TRAIN_BATCH, minibatch_size=180, num_epochs=1)
        # An env runner that dies must fail the test, not be restarted behind its back.
        .fault_tolerance(restart_failed_env_runners=False, ignore_env_runner_failures=False)
        .debugging(seed=0)
    )
    assert config.enable_rl_module_and_learner and config.enable_env_runner_and_connector_v2
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()

    assert result["fault_tolerance"]["num_healthy_workers"] == N_RUNNERS
    assert result["fault_tolerance"]["num_remote_worker_restarts"] == 0
    runners = result["env_runners"]
    assert runners["num_env_steps_sampled"] >= TRAIN_BATCH
    assert result["num_env_steps_sampled_lifetime"] >= TRAIN_BATCH
    # Episode ends were crossed, on every sub-env at least twice, and not all at the time
    # limit: some episodes ended in a fall, so the sub-envs' ends were staggered.
    assert runners["num_episodes"] >= 2 * N_RUNNERS * ENVS_PER_RUNNER
    assert runners["episode_len_max"] <= MAX_EPISODE_STEPS
    assert runners["episode_len_min"] < MAX_EPISODE_STEPS
    assert math.isfinite(runners["episode_return_mean"])

    learner = result["learners"]["default_policy"]
    for name in ("total_loss", "policy_loss", "vf_loss"):
        assert math.isfinite(float(learner[name])), (name, learner[name])
    assert learner["num_module_steps_trained"] >= TRAIN_BATCH
