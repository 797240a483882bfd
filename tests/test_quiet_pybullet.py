"""PyBullet's import and connect messages are hidden (``quadenv.bullet``), in a fresh process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from quadenv.bullet import quiet_output

MAKE_AND_RESET = ("import gymnasium as gym; env = gym.make('quadenv:QuadImpact-v0'); "
                  "env.reset(seed=0)")


@pytest.mark.parametrize("code", [
    MAKE_AND_RESET,
    "from quadenv.robot import Scene; Scene().close(); Scene().close()",
])
def test_a_fresh_process_prints_nothing(code: str) -> None:
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert run.stdout == ""
    for message in ("pybullet build time", "argv[0]="):
        assert message not in run.stderr


def test_quiet_output_restores_the_descriptors(capfd) -> None:
    """What C code writes to descriptors 1 and 2 meanwhile is gone; afterwards all is back."""
    with quiet_output():
        os.write(1, b"hidden\n")
        os.write(2, b"hidden too\n")
    os.write(1, b"shown\n")
    os.write(2, b"shown too\n")
    out, err = capfd.readouterr()
    assert (out, err) == ("shown\n", "shown too\n")
