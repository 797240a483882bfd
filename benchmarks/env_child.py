"""Wall time per env step with the code of the tree it runs in (a child process of
``bench_env.py``; run with that tree as cwd and ``PYTHONPATH``), or of pybullet's
``MinitaurBulletEnv`` (``--minitaur``).

    python PATH/benchmarks/env_child.py [--minitaur] [--steps 400] [--seed 0]

Each case (QuadImpact-v0 and QuadImpactEvents-v0 on the mixed course with their default
arm, a 50 m course so no episode ends at the finish; or Minitaur) with zero and with uniform
random actions (a new one per step, seeded): a warm-up, then ``--steps`` timed steps;
episodes that end are reset, reset time not counted. Prints one JSON line
``{case: {"s_per_step": wall s, "sim_dt_s": simulated s per step}}``; the simulated time is
the env's own (``env.unwrapped.dt``; Minitaur: ``_time_step * _action_repeat``). Imports only
what every version of the project has.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

V0, EVENTS = "QuadImpact-v0", "QuadImpactEvents-v0"
ACTIONS = ("zero", "random")
WARMUP_STEPS = 20


def case_name(env: str, actions: str) -> str:
    """A case's key: "QuadImpact-v0/zero", "Minitaur/random", ..."""
    return f"{env}/{actions}"


def make_quadimpact(env_id: str):
    """The env class itself (no gym wrappers), mixed course 50 m long, default arm."""
    if env_id == EVENTS:
        from quadenv.event_env import QuadImpactEventEnv

        return QuadImpactEventEnv(terrain="mixed", course_length=50.0)
    from quadenv.env import QuadImpactEnv

    return QuadImpactEnv(terrain="mixed", course_length=50.0)


def time_steps(env, steps: int, seed: int, actions: str, old_api: bool = False) -> float:
    """Wall seconds per ``env.step`` over ``steps`` steps after a warm-up; ``old_api``:
    gym's ``reset() -> obs`` and 4-tuple ``step`` (Minitaur)."""
    rng, shape = np.random.default_rng(seed), env.action_space.shape

    def action() -> np.ndarray:
        return (rng.uniform(-1.0, 1.0, shape) if actions == "random"
                else np.zeros(shape)).astype(np.float32)

    def reset() -> None:
        env.reset() if old_api else env.reset(seed=int(rng.integers(1 << 31)))

    def step(a) -> bool:
        out = env.step(a)
        return bool(out[2]) if old_api else bool(out[2] or out[3])

    reset()
    for _ in range(WARMUP_STEPS):  # compiled kernels, caches
        if step(action()):
            reset()
    total = 0.0
    for _ in range(steps):
        next_action = action()
        start = time.perf_counter()
        done = step(next_action)
        total += time.perf_counter() - start
        if done:
            reset()
    return total / steps


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minitaur", action="store_true")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    out = {}
    if args.minitaur:
        from minitaur_yardstick import make_minitaur, sim_seconds_per_step

        env = make_minitaur()
        for actions in ACTIONS:
            out[case_name("Minitaur", actions)] = {
                "s_per_step": time_steps(env, args.steps, args.seed, actions, old_api=True),
                "sim_dt_s": sim_seconds_per_step(env)}
        env.close()
    else:
        for env_id in (V0, EVENTS):
            env = make_quadimpact(env_id)
            for actions in ACTIONS:
                out[case_name(env_id, actions)] = {
                    "s_per_step": time_steps(env, args.steps, args.seed, actions),
                    "sim_dt_s": float(env.unwrapped.dt)}
            env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
