"""Where an env step's time goes: cProfile of zero-action steps, attributed to parts.

    python benchmarks/profile_env.py [--steps 300] [--terrain mixed] [--out-dir results]

For ``QuadImpact-v0`` and ``QuadImpactEvents-v0`` (estimated channel), on a 50 m course
(no episode ends at the finish), after a warm-up: each function's own time (cProfile's
``tottime``) is put in one part by the module and name it belongs to (``PARTS``), and the
table gives microseconds per control tick (the step's 25 ticks). cProfile slows Python
code more than the C calls it times, so the wall time per tick without the profiler is
printed beside it, and the parts are scaled to it (``scaled``: each part's share of the
profiled total times the unprofiled time): the shares are the finding, the absolute
figures are this machine's. Writes ``profile_env.json`` and ``profile_env.md`` to
``--out-dir``.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time
from pathlib import Path

import numpy as np

from estimator.fileio import atomic_path

# (part, predicate on (file, function name)); the first match wins, the rest is "python".
PARTS: tuple[tuple[str, object], ...] = (
    ("physics (stepSimulation)", lambda f, n: "stepSimulation" in n),
    ("contact scan (getContactPoints + scan)",
     lambda f, n: "getContactPoints" in n or n == "_scan_contacts"),
    ("joint and base state reads",
     lambda f, n: any(k in n for k in ("getJointStates", "getBaseVelocity",
                                       "getBasePositionAndOrientation", "getLinkState",
                                       "getEulerFromQuaternion", "getMatrixFromQuaternion"))),
    ("motor command (setJointMotorControlArray)",
     lambda f, n: "setJointMotorControlArray" in n),
    ("actuator + sensors (numba)",
     lambda f, n: n in ("sensed_actuate_tick", "actuate_tick", "sense_block", "sense_imu")),
    ("gait (trot / events, swing curve, IK)",
     lambda f, n: any(k in f for k in ("quadenv/trot.py", "quadenv/events.py",
                                       "quadenv/swing.py", "estimator/kinematics.py"))),
    ("estimator (pipeline, kernels)",
     lambda f, n: any(k in f for k in ("estimator/pipeline.py", "estimator/kernels.py",
                                       "estimator/tick.py", "estimator/impact.py"))
     or n in ("fused_run", "fused_step")),
    ("IMU body features", lambda f, n: "estimator/body.py" in f),
    ("task, terrain, features",
     lambda f, n: any(k in f for k in ("quadenv/task.py", "quadenv/terrain.py",
                                       "quadenv/contact_features.py"))),
    ("observation + info", lambda f, n: n in ("_observation", "_info", "_arrays_of")),
    ("robot.track's own Python", lambda f, n: "quadenv/robot.py" in f),
    ("numpy calls", lambda f, n: "numpy" in f or f == "~" and "numpy" in n),
)
TICKS_PER_STEP = 25


def make_env(env_id: str, terrain: str):
    if env_id == "QuadImpact-v0":
        from quadenv.env import QuadImpactEnv

        return QuadImpactEnv(terrain=terrain, impact_obs="estimated", course_length=50.0)
    from quadenv.event_env import QuadImpactEventEnv

    return QuadImpactEventEnv(terrain=terrain, channel="estimated", course_length=50.0)


def run_steps(env, steps: int) -> float:
    action = np.zeros(env.action_space.shape)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset(seed=1)
    return time.perf_counter() - start


def profile(env_id: str, terrain: str, steps: int) -> dict:
    env = make_env(env_id, terrain)
    env.reset(seed=0)
    run_steps(env, 20)  # warm-up: compiled kernels, caches
    plain = run_steps(env, steps)
    profiler = cProfile.Profile()
    profiler.enable()
    profiled = run_steps(env, steps)
    profiler.disable()
    env.close()
    stats = pstats.Stats(profiler).stats  # {(file, line, name): (cc, nc, tt, ct, callers)}
    parts = {name: 0.0 for name, _ in PARTS} | {"other Python": 0.0}
    for (file, _, name), (_, _, own, _, _) in stats.items():
        part = next((p for p, match in PARTS if match(file, name)), "other Python")
        parts[part] += own
    ticks = steps * TICKS_PER_STEP
    total = sum(parts.values())
    plain_us = plain / ticks * 1e6
    return {
        "env_id": env_id, "terrain": terrain, "steps": steps,
        "wall_us_per_tick": plain_us, "profiled_us_per_tick": profiled / ticks * 1e6,
        "realtime_factor": 1e3 / plain_us,
        "parts_us_per_tick": {p: t / ticks * 1e6 for p, t in parts.items()},
        "parts_scaled_us_per_tick": {p: t / total * plain_us for p, t in parts.items()},
    }


def markdown(results: list[dict]) -> str:
    lines = ["# Where an env step's time goes", "",
             "cProfile of zero-action steps on a 50 m course, estimated channel; "
             "µs per control tick: each part's own time under the profiler, and its share "
             "applied to the unprofiled wall time (scaled). `python benchmarks/profile_env.py`.",
             ""]
    heads = [f"{r['env_id']} ({r['terrain']})" for r in results]
    lines.append("| part | " + " | ".join(f"{h}: profiled | scaled" for h in heads) + " |")
    lines.append("|---|" + "---|---|" * len(results))
    for part in results[0]["parts_us_per_tick"]:
        cells = [f"{r['parts_us_per_tick'][part]:.1f} | {r['parts_scaled_us_per_tick'][part]:.1f}"
                 for r in results]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    lines.append("| **total** | " + " | ".join(
        f"{r['profiled_us_per_tick']:.1f} | {r['wall_us_per_tick']:.1f}" for r in results) + " |")
    lines += ["", "Real time factor without the profiler: " + ", ".join(
        f"{h} {r['realtime_factor']:.1f}x" for h, r in zip(heads, results, strict=True)) + "."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--terrain", default="mixed")
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if args.steps < 10:
        parser.error("--steps must be >= 10")
    results = [profile(env_id, args.terrain, args.steps)
               for env_id in ("QuadImpact-v0", "QuadImpactEvents-v0")]
    text = markdown(results)
    print(text)
    with atomic_path(args.out_dir / "profile_env.json", suffix=".json") as tmp:
        tmp.write_text(json.dumps(results, indent=1))
    with atomic_path(args.out_dir / "profile_env.md", suffix=".md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
