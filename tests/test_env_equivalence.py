"""Every registered env ID gives bit-identical episodes across refactors of the env classes.

Each case makes an env by its registered ID, resets it with a seed and runs seeded uniform
random actions for up to ``STEPS`` steps (or until the episode ends), hashing step by step
every observation byte, reward, terminated/truncated flag and every ``info`` value (sha256),
plus ``last_swing`` and the ``last_block`` arrays at the end. The digests of the code at
the time are stored per CPU family in ``tests/data/``; this test recomputes them.

Bit-identical holds on one CPU family only: numpy's tanh and BLAS's matmul take other
kernels on a CPU with AVX-512, and the paper's ANN (every ``ann-ukf`` case) then differs in
the last bits. ``rollout_digests.json`` was recorded on x86-64 without AVX-512;
``rollout_digests_avx512.json`` on an AVX-512 machine (2026-12-25), from the same code,
where every default-estimator case matched the first file and every ``ann-ukf`` case
differed. On a family with no file the test is skipped and says how to record one.

Regenerate (only when a behaviour change is intended, and say so in the commit; it writes
the current CPU family's file):

    python tests/test_env_equivalence.py --regenerate
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quadenv


def cpu_family() -> str:
    """"avx512" where numpy dispatches to AVX-512 kernels, else "baseline"."""
    from numpy._core._multiarray_umath import __cpu_features__

    return "avx512" if __cpu_features__.get("AVX512F") else "baseline"


DIGEST_FILES = {"baseline": "rollout_digests.json", "avx512": "rollout_digests_avx512.json"}
DIGESTS = Path(__file__).parent / "data" / DIGEST_FILES[cpu_family()]
STEPS = 40
SEED = 7

# (case name, env ID, kwargs). Every registered ID with its defaults, each observation arm
# on the mixed ID, and a few non-default variants per family, at the default 500 Hz; and
# the same at 1 kHz (``ONE_KHZ``, one argument away), whose digests are the ones recorded
# when 1 kHz was the default (before issue 31): the old rate's episodes are bit-identical.
# The digests were recorded when QuadImpact-v0 named its arm ``impact_obs`` (now
# ``channel``, the same values). QuadImpact-v0's were regenerated when its info gained the
# any-link truth (issue 32); with those two keys left out of the hash they equalled the
# recorded ones.
V0_ARM = "channel"
ONE_KHZ = {"control_hz": 1000.0, "policy_hz": 40.0}
_VARIANTS: list[tuple[str, str, dict]] = (
    [(env_id, env_id, {}) for env_id in quadenv.ENV_IDS]
    + [(env_id, env_id, {}) for env_id in quadenv.EVENT_ENV_IDS]
    + [(f"QuadImpact-v0[{arm}]", "QuadImpact-v0", {V0_ARM: arm})
       for arm in ("estimated_with_std", "true", "none")]
    + [(f"QuadImpactEvents-v0[{arm}]", "QuadImpactEvents-v0", {"channel": arm})
       for arm in ("blind", "currents", "true")]
    + [("QuadImpact-v0[ideal sensors, base_action]", "QuadImpact-v0",
        {"sensors": None, "base_action": (0.5, 0.0, 1.0)}),
       ("QuadImpactEvents-v0[leveling, base_action]", "QuadImpactEvents-v0",
        {"leveling": True, "base_action": (0.5, 0.0, 1.0)}),
       ("QuadImpactEventsSteps-v0[ideal sensors, shuffle]", "QuadImpactEventsSteps-v0",
        {"sensors": None, "shuffle_channel": True}),
       ("QuadImpactEventsObstacles-v0[true, shuffle features, history 2]",
        "QuadImpactEventsObstacles-v0",
        {"channel": "true", "shuffle_channel": "features", "history": 2})]
)
# The variants above were recorded when the paper's ann-ukf was the envs' only estimator;
# they name it, and their digests stand. The momentum observer, the default since issue 32,
# has its own cases: every registered ID with its defaults.
PAPER = {"estimator": "ann-ukf"}
CASES: list[tuple[str, str, dict]] = (
    [(name, env_id, {**PAPER, **kwargs}) for name, env_id, kwargs in _VARIANTS]
    + [(f"{name} @1kHz", env_id, {**PAPER, **kwargs, **ONE_KHZ})
       for name, env_id, kwargs in _VARIANTS]
    + [("QuadImpactSteps-v0[50 Hz policy]", "QuadImpactSteps-v0",
        {**PAPER, "policy_hz": 50.0})]
    + [(f"{env_id} [default estimator]", env_id, {})
       for env_id in (*quadenv.ENV_IDS, *quadenv.EVENT_ENV_IDS)]
)


def _feed(h, value) -> None:
    """Hash ``value`` bit-exactly, with its type, dtype and shape."""
    if isinstance(value, dict):
        h.update(b"{")
        for key in sorted(value):
            h.update(str(key).encode() + b":")
            _feed(h, value[key])
        h.update(b"}")
    elif isinstance(value, np.ndarray):
        value = np.ascontiguousarray(value)
        h.update(f"nd{value.dtype.str}{value.shape}".encode() + value.tobytes())
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"b1" if value else b"b0")
    elif isinstance(value, (int, np.integer)):
        h.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.floating)):
        h.update(b"f" + np.float64(value).tobytes())
    elif isinstance(value, str):
        h.update(b"s" + value.encode())
    elif value is None:
        h.update(b"None")
    elif dataclasses.is_dataclass(value):
        _feed(h, {f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
    else:
        raise TypeError(f"cannot hash {type(value).__name__}")


def rollout_digest(env_id: str, kwargs: dict, steps: int = STEPS, seed: int = SEED) -> str:
    """The sha256 of one seeded episode prefix under seeded uniform random actions."""
    h = hashlib.sha256()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make(f"quadenv:{env_id}", **kwargs)
    rng = np.random.default_rng(seed)
    try:
        obs, info = env.reset(seed=seed)
        _feed(h, {"obs": obs, "info": info})
        for _ in range(steps):
            action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            _feed(h, {"obs": obs, "reward": reward, "terminated": terminated,
                      "truncated": truncated, "info": info,
                      "last_swing": env.unwrapped.last_swing})
            if terminated or truncated:
                break
        record, estimate = env.unwrapped.last_block
        # The ann-ukf's own result (the ContactEstimate's arrays are its fields), as hashed
        # before the estimator protocol.
        _feed(h, {"record": record, "estimate": estimate.detail})
    finally:
        env.close()
    return h.hexdigest()


def all_digests() -> dict[str, str]:
    return {name: rollout_digest(env_id, kwargs) for name, env_id, kwargs in CASES}


def test_cases_cover_every_registered_id() -> None:
    ids = {env_id for _, env_id, _ in CASES}
    assert ids == {*quadenv.ENV_IDS, *quadenv.EVENT_ENV_IDS}


@pytest.mark.parametrize("name, env_id, kwargs", CASES, ids=[c[0] for c in CASES])
def test_rollout_is_bit_identical_to_the_recorded_one(name, env_id, kwargs) -> None:
    if not DIGESTS.is_file():
        pytest.skip(f"no digests recorded for this CPU family ({cpu_family()}): record "
                    "them from a commit known to be right with --regenerate")
    recorded = json.loads(DIGESTS.read_text())
    assert set(recorded) == {c[0] for c in CASES}, "regenerate: the cases changed"
    assert rollout_digest(env_id, kwargs) == recorded[name]


if __name__ == "__main__":
    if sys.argv[1:] != ["--regenerate"]:
        sys.exit(__doc__)
    DIGESTS.parent.mkdir(parents=True, exist_ok=True)
    DIGESTS.write_text(json.dumps(all_digests(), indent=2) + "\n")
    print(f"wrote {len(CASES)} digests to {DIGESTS}")
