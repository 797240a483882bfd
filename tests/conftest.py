"""Shared fixtures: seeded generators and a hung robot in its own PyBullet client."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from quadenv.robot import Quadruped, Scene

# One torch thread per test process, as training does (agents.training, examples/ppo_vector):
# the nets here are tiny, and with pytest-xdist's workers (one per core) torch's own threads
# per process would oversubscribe the cores; its spinning threads then slow a small fit many
# times over on a loaded machine.
torch.set_num_threads(1)


# Compiles (and caches) the numba kernels of both envs and the estimator in one process.
WARM_NUMBA = """
import gymnasium as gym
import estimator.impact, estimator.ukf, estimator.kernels
for env_id in ("quadenv:QuadImpact-v0", "quadenv:QuadImpactEvents-v0"):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
"""


def pytest_configure(config: pytest.Config) -> None:
    # numba's on-disk cache is not safe when two processes compile the same function at once
    # (numba issue 10128: a gufunc's cache race segfaults the loader, seen here in a fresh
    # clone under two xdist workers). So the xdist controller compiles everything once,
    # before its workers start; they then only read the cache.
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    done = subprocess.run([sys.executable, "-c", WARM_NUMBA], capture_output=True, text=True,
                          timeout=900)
    if done.returncode != 0:
        raise pytest.UsageError(f"compiling the numba kernels before the xdist workers start "
                                f"failed:\n{done.stderr[-3000:]}")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def hung_robot():
    with Scene() as scene:
        robot = Quadruped(
            scene, np.random.default_rng(7), base_position=(0.0, 0.0, 1.5), fixed_base=True
        )
        yield robot
