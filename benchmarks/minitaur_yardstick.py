"""pybullet's own ``MinitaurBulletEnv`` (``pybullet_envs``, in the pybullet wheel) as a speed
yardstick for ``bench_env.py``, importable without the old ``gym`` package.

``pybullet_envs`` imports ``gym`` (and ``pkg_resources``), which are not installed. Inside
the benchmark's Minitaur child process only, ``install_shims`` registers ``gymnasium`` under
the name ``gym`` in ``sys.modules`` (``gym.Env``, ``gym.spaces``, ``gym.utils.seeding``: the
API the Minitaur env uses) and a ``pkg_resources`` with ``parse_version``; the packages
``pybullet_envs`` and ``pybullet_envs.bullet`` are entered as bare packages, so their
``__init__`` (which registers every env with gym) does not run. The env keeps its old API:
``reset() -> obs``, ``step(a) -> (obs, reward, done, info)``.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path


def install_shims() -> None:
    """``gym`` (gymnasium), ``pkg_resources.parse_version`` and bare ``pybullet_envs``
    packages in ``sys.modules`` (only those not there already)."""
    import gymnasium
    import gymnasium.spaces
    import gymnasium.utils.seeding
    from packaging.version import parse

    for name, module in (("gym", gymnasium), ("gym.spaces", gymnasium.spaces),
                         ("gym.utils", gymnasium.utils),
                         ("gym.utils.seeding", gymnasium.utils.seeding)):
        sys.modules.setdefault(name, module)
    if "pkg_resources" not in sys.modules:
        shim = types.ModuleType("pkg_resources")
        shim.parse_version = parse
        sys.modules["pkg_resources"] = shim
    spec = importlib.util.find_spec("pybullet_envs")  # finds it without importing it
    if spec is None or spec.submodule_search_locations is None:
        raise ModuleNotFoundError("pybullet_envs is not installed (it ships with pybullet)")
    root = Path(next(iter(spec.submodule_search_locations)))
    for name, folder in (("pybullet_envs", root), ("pybullet_envs.bullet", root / "bullet")):
        if name not in sys.modules:
            package = types.ModuleType(name)
            package.__path__ = [str(folder)]
            sys.modules[name] = package


def make_minitaur():
    """``MinitaurBulletEnv`` with its defaults (``MinitaurBulletEnv-v0``'s: accurate motor
    model, 2 ms physics ticks, 5 per step)."""
    install_shims()
    from pybullet_envs.bullet.minitaur_gym_env import MinitaurBulletEnv

    return MinitaurBulletEnv()


def sim_seconds_per_step(env) -> float:
    """Simulated seconds per Minitaur env step: its ``_time_step * _action_repeat``."""
    return float(env._time_step * env._action_repeat)
