"""Shared fixtures: seeded generators and a hung robot in its own PyBullet client."""

from __future__ import annotations

import numpy as np
import pytest

from quadenv.robot import Quadruped, Scene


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
