"""Shared fixtures: seeded generators and a hung robot in its own PyBullet client."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from quadenv.robot import Quadruped, Scene

# One torch thread per test process, as training does (agents.training, examples/ppo_vector):
# the nets here are tiny, and with pytest-xdist's workers (one per core) torch's own threads
# per process would oversubscribe the cores; its spinning threads then slow a small fit many
# times over on a loaded machine.
torch.set_num_threads(1)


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
