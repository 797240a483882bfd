"""The contact-estimator protocol and registry: every built-in follows it, bad plug-ins get
clear errors, and a third-party estimator installed as its own package runs in the env by
name."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import estimator
from estimator import (
    ContactEstimate,
    EstimatorError,
    RobotDescription,
    SensorBlock,
    estimator_names,
    make_estimator,
    register_estimator,
)
from estimator.registry import _REGISTERED, check_estimate
from quadenv.base_env import env_estimator

HIPS = np.array([[0.22, 0.18, 0.0], [0.22, -0.18, 0.0], [-0.22, 0.18, 0.0],
                 [-0.22, -0.18, 0.0]])
BUILTINS = ("ann-ukf", "raw-residual", "momentum-observer", "momentum-hybrid", "oracle",
            "inverse-dynamics")


def standing_block(n: int, truth: bool = True) -> SensorBlock:
    """A level robot standing still: legs bent, gravity on the accelerometer."""
    from estimator.protocol import ContactTruth

    q = np.tile([0.6, 1.2], (n, 4, 1))
    return SensorBlock(q, np.zeros((n, 4, 2)), np.full((n, 4, 2), 0.3), np.zeros((n, 3)),
                       np.tile([0.0, 0.0, 9.81], (n, 1)),
                       ContactTruth(np.full((n, 4), 20.0), np.full((n, 4), 20.0))
                       if truth else None)


@pytest.fixture
def clean_registry():
    before = dict(_REGISTERED)
    yield
    _REGISTERED.clear()
    _REGISTERED.update(before)


def test_every_builtin_is_registered_and_the_package_exports_the_api() -> None:
    assert set(BUILTINS) <= set(estimator_names())
    for name in ("ImpactEstimator", "ContactEstimator", "make_estimator", "SensorBlock"):
        assert name in estimator.__all__ and getattr(estimator, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        estimator.nope  # noqa: B018


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_follows_the_protocol(name: str) -> None:
    est = make_estimator(name, control_hz=500.0)
    assert est.name == name and est.dt == pytest.approx(2e-3)
    block = standing_block(13)
    est.reset(block.ticks(0, 1), RobotDescription(HIPS))
    out = est.run(block.ticks(1))
    assert isinstance(out, ContactEstimate)
    assert out.force.shape == (12, 4, 2) and out.detected.dtype == np.bool_
    assert np.all(np.isfinite(out.force)) and np.all(out.force_magnitude >= 0)


def test_missing_readings_never_reach_the_estimate_as_nan() -> None:
    for name in ("ann-ukf", "raw-residual", "momentum-observer", "momentum-hybrid"):
        est = make_estimator(name, control_hz=500.0)
        block = standing_block(13)
        est.reset(block.ticks(0, 1), RobotDescription(HIPS))
        q, current = block.q.copy(), block.current.copy()
        q[3:6, 1] = np.nan
        current[4:9, 2, 0] = np.nan
        holed = SensorBlock(q, block.dq, current, block.gyro, block.accel)
        out = est.run(holed.ticks(1))  # CheckedEstimator raises on any NaN
        assert np.all(np.isfinite(out.force)), name


def test_the_oracle_needs_the_simulators_truth() -> None:
    est = make_estimator("oracle", control_hz=500.0)
    with pytest.raises(EstimatorError, match="oracle.*SensorBlock.truth"):
        est.reset(standing_block(1, truth=False), RobotDescription(HIPS))
    est.reset(standing_block(1), RobotDescription(HIPS))
    out = est.run(standing_block(3))
    assert out.detected.all() and np.allclose(out.force_magnitude, 20.0)


def test_an_unknown_name_lists_the_registered_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown estimator 'nope'; registered: .*ann-ukf"):
        make_estimator("nope")
    with pytest.raises(ValueError, match="unknown estimator 'nope'"):
        gym.make("quadenv:QuadImpactFlat-v0", estimator="nope")


class _Plugin:
    """A protocol estimator whose outputs a test corrupts."""

    name = "bad"
    has_std = False

    def __init__(self, *, control_hz: float, fault: str = "none") -> None:
        self.dt, self.fault = 1.0 / control_hz, fault

    def reset(self, first, robot) -> None:
        pass

    def run(self, block: SensorBlock) -> ContactEstimate:
        n = block.n_ticks
        force, flag = np.zeros((n, 4, 2)), np.zeros((n, 4), bool)
        if self.fault == "shape":
            force = np.zeros((n, 2))
        elif self.fault == "dtype":
            flag = np.zeros((n, 4))
        elif self.fault == "nan":
            force[0, 0, 0] = np.nan
        elif self.fault == "type":
            return {"force": force}
        return ContactEstimate(force, np.linalg.norm(force, axis=-1), flag)


@pytest.mark.parametrize("fault, message", [
    ("shape", r"'bad' returned force of shape \(99, 2\); the protocol's is \(99, 4, 2\)"),
    ("dtype", "'bad' returned detected of dtype float64; it must be bool"),
    ("nan", "'bad' returned NaN or inf in force"),
    ("type", "'bad' returned a dict from run"),
])
def test_bad_outputs_get_errors_naming_the_estimator(clean_registry, fault, message) -> None:
    register_estimator("bad", _Plugin)
    env = gym.make("quadenv:QuadImpactFlat-v0", estimator="bad",
                   estimator_options={"fault": fault})
    with pytest.raises(EstimatorError, match=message):
        env.reset(seed=0)
    env.close()


def test_bad_plugins_are_refused_when_built(clean_registry) -> None:
    register_estimator("no-run", lambda control_hz: type("X", (), {"dt": 1 / control_hz,
                                                                    "has_std": False,
                                                                    "reset": print})())
    with pytest.raises(EstimatorError, match="'X'.*lacks run"):
        make_estimator("no-run", 500.0)
    register_estimator("slow", lambda control_hz: _Plugin(control_hz=100.0))
    with pytest.raises(EstimatorError, match="runs at dt = 0.01 s, not at the control rate"):
        make_estimator("slow", 500.0)
    with pytest.raises(EstimatorError, match="'bad' rejected its options"):
        register_estimator("bad", _Plugin)
        make_estimator("bad", 500.0, {"colour": "red"})
    with pytest.raises(ValueError, match="already registered"):
        register_estimator("ann-ukf", _Plugin)
    register_estimator("broken", "no_such_module:factory")
    with pytest.raises(EstimatorError, match="'broken' .* failed to load: ModuleNotFoundError"):
        make_estimator("broken", 500.0)
    check_estimate("bad", ContactEstimate(np.zeros((2, 4, 2)), np.zeros((2, 4)),
                                          np.zeros((2, 4), bool)), 2, has_std=False)


def test_the_envs_legacy_estimator_arguments_are_the_ann_ukfs_options() -> None:
    est = env_estimator("ann-ukf", None, 500.0, with_std=False, model="extended")
    assert est.inner.model_name == "extended"
    with pytest.raises(ValueError, match="once"):
        env_estimator("ann-ukf", {"model": "paper"}, 500.0, False, model="extended")
    with pytest.raises(ValueError, match="the ann-ukf's options"):
        env_estimator("oracle", None, 500.0, False, model="extended")
    with pytest.raises(ValueError, match="needs an estimator with force_std"):
        gym.make("quadenv:QuadImpactFlat-v0", channel="estimated_with_std", estimator="oracle")


@pytest.mark.parametrize("env_id", ["QuadImpactFlat-v0", "QuadImpactEventsFlat-v0"])
def test_an_estimator_object_runs_in_the_env(env_id: str) -> None:
    """An object (not a name) is used as given, checked; the oracle's flags equal the any-link
    truth of the env's info."""
    oracle = estimator.OracleEstimator(control_hz=500.0)
    env = gym.make(f"quadenv:{env_id}", estimator=oracle)
    env.reset(seed=3)
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())
    np.testing.assert_array_equal(info["estimated_contact_ticks"], info["true_leg_contact_ticks"])
    assert env.unwrapped.estimator.inner is oracle
    env.close()


PLUGIN_PYPROJECT = """
[build-system]
requires = ["setuptools"]
build-backend = "setuptools.build_meta"

[project]
name = "tiny-contact-plugin"
version = "0.1"

[project.entry-points."quadimpact.estimators"]
tiny-threshold = "tiny_contact_plugin:TinyThreshold"
"""

PLUGIN_MODULE = '''
"""A third-party estimator: contact where a joint's current exceeds a fixed level."""
import numpy as np
from estimator import ContactEstimate


class TinyThreshold:
    name = "tiny-threshold"
    has_std = False

    def __init__(self, *, control_hz, level=2.0):
        self.dt, self.level = 1.0 / control_hz, level

    def reset(self, first, robot):
        pass

    def run(self, block):
        current = np.nan_to_num(np.abs(block.current))
        flag = np.any(current > self.level, axis=-1)
        force = np.zeros(flag.shape + (2,))
        force[..., 1] = np.where(flag, current.max(axis=-1), 0.0)
        return ContactEstimate(force, force[..., 1].copy(), flag)
'''


def test_a_pip_installed_plugin_runs_in_the_env_by_name(tmp_path: Path) -> None:
    """A separate package, built and installed by pip into its own folder, registers through
    the entry-point group; a fresh interpreter that sees that folder runs it in both envs."""
    source = tmp_path / "src"
    (source / "tiny_contact_plugin").mkdir(parents=True)
    (source / "pyproject.toml").write_text(textwrap.dedent(PLUGIN_PYPROJECT))
    (source / "tiny_contact_plugin" / "__init__.py").write_text(PLUGIN_MODULE)
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target),
                    str(source)], check=True, capture_output=True)
    script = textwrap.dedent("""
        import json, gymnasium as gym
        from estimator import estimator_names
        out = {"names": estimator_names()}
        for env_id in ("QuadImpactFlat-v0", "QuadImpactEventsFlat-v0"):
            env = gym.make("quadenv:" + env_id, estimator="tiny-threshold",
                           estimator_options={"level": 1.0})
            env.reset(seed=0)
            for _ in range(3):
                obs, *_ , info = env.step(env.action_space.sample())
            out[env_id] = [env.unwrapped.estimator.name,
                           bool(info["estimated_contact_ticks"].any())]
        print(json.dumps(out))
    """)
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env=env, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert "tiny-threshold" in out["names"]
    for env_id in ("QuadImpactFlat-v0", "QuadImpactEventsFlat-v0"):
        assert out[env_id] == ["tiny-threshold", True]


def test_the_envs_default_is_the_hybrid_where_its_network_ships() -> None:
    from estimator import default_estimator

    assert default_estimator(500.0) == default_estimator(1000.0) == "momentum-hybrid"
    assert default_estimator(800.0) == "momentum-observer"
    env = gym.make("quadenv:QuadImpactFlat-v0")
    assert env.unwrapped.estimator.name == "momentum-hybrid"
    env.close()
    legacy = gym.make("quadenv:QuadImpactFlat-v0", estimator_model="extended")
    assert legacy.unwrapped.estimator.name == "ann-ukf"
    legacy.close()


@pytest.mark.parametrize("name", ["ann-ukf", "momentum-observer", "momentum-hybrid"])
def test_the_std_channel_runs_on_every_estimator_with_a_floor(name: str) -> None:
    env = gym.make("quadenv:QuadImpact-v0", channel="estimated_with_std", estimator=name)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
    floor = obs[env.unwrapped.layout["impact_force_std"]]
    assert np.all(np.isfinite(floor)) and np.all(floor >= 0) and floor.max() > 0
    env.close()
