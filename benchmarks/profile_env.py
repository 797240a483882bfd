"""Where an env step's time goes: cProfile of zero-action steps, attributed to parts.

    python benchmarks/profile_env.py [--steps 300] [--terrain mixed] [--baseline SRC]

For ``QuadImpact-v0`` and ``QuadImpactEvents-v0`` (estimated channel), on a 50 m course
(no episode ends at the finish), after a warm-up: each function's own time (cProfile's
``tottime``) is put in one part by the module and name it belongs to (``PARTS``), and the
table gives microseconds per simulated millisecond (a tick at 1 kHz, half of one at the
default 500 Hz: the unit that compares rates). cProfile slows Python
code more than the C calls it times, so the wall time per simulated ms without the profiler is
printed beside it, and the parts are scaled to it (``scaled``: each part's share of the
profiled total times the unprofiled time): the shares are the finding, the absolute
figures are this machine's. With ``--baseline SRC`` (a checkout of another version) the
same profile of that version's code runs in a child process in this run, and the table
puts its columns (before) beside this tree's (after). Writes ``profile_env.json`` and
``profile_env.md`` to ``--out-dir``.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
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
    ("IMU body features", lambda f, n: "estimator/body.py" in f or n == "body_features"),
    ("gait (trot / events, swing curve, IK)",
     lambda f, n: any(k in f for k in ("quadenv/trot.py", "quadenv/events.py",
                                       "quadenv/swing.py", "estimator/kinematics.py",
                                       "quadenv/gait_kernels.py"))),
    ("estimator (pipeline, kernels)",
     lambda f, n: any(k in f for k in ("estimator/pipeline.py", "estimator/kernels.py",
                                       "estimator/tick.py", "estimator/impact.py"))
     or n in ("fused_run", "fused_step")),
    ("task, terrain, features",
     lambda f, n: any(k in f for k in ("quadenv/task.py", "quadenv/terrain.py",
                                       "quadenv/contact_features.py"))),
    ("observation + info", lambda f, n: n in ("_observation", "_info", "_arrays_of")),
    ("robot.track's own Python", lambda f, n: "quadenv/robot.py" in f),
    ("numpy calls", lambda f, n: "numpy" in f or f == "~" and "numpy" in n),
)


def make_env(env_id: str, terrain: str):
    if env_id == "QuadImpact-v0":
        from quadenv.env import QuadImpactEnv

        try:
            return QuadImpactEnv(terrain=terrain, channel="estimated", course_length=50.0)
        except TypeError:  # a baseline from before v0's arm was named channel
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
    sim_ms = steps * env.unwrapped.dt * 1e3  # simulated milliseconds profiled
    total = sum(parts.values())
    plain_us = plain / sim_ms * 1e6
    return {
        "env_id": env_id, "terrain": terrain, "steps": steps,
        "control_hz": float(getattr(env.unwrapped, "control_hz", 1000.0)),
        "wall_us_per_sim_ms": plain_us, "profiled_us_per_sim_ms": profiled / sim_ms * 1e6,
        "realtime_factor": 1e3 / plain_us,
        "parts_us_per_sim_ms": {p: t / sim_ms * 1e6 for p, t in parts.items()},
        "parts_scaled_us_per_sim_ms": {p: t / total * plain_us for p, t in parts.items()},
    }


def markdown(results: list[dict], before: list[dict] | None = None) -> str:
    """The table; with ``before`` (the baseline's results, same envs) its columns first."""
    lines = ["# Where an env step's time goes", "",
             "cProfile of zero-action steps on a 50 m course, estimated channel; "
             "µs per simulated ms: each part's own time under the profiler, and its share "
             "applied to the unprofiled wall time (scaled). `python benchmarks/profile_env.py"
             + (" --baseline SRC`: before = the baseline tree's code, after = this tree's, "
                "both profiled in this run." if before else "`."), ""]
    columns = []
    for i, r in enumerate(results):
        name = f"{r['env_id']} ({r['terrain']})"
        if before:
            columns.append((f"{name} before", before[i]))
        columns.append((f"{name}{' after' if before else ''}", r))
    lines.append("| part | " + " | ".join(f"{h}: profiled | scaled" for h, _ in columns) + " |")
    lines.append("|---|" + "---|---|" * len(columns))
    parts = list(dict.fromkeys(p for _, r in columns for p in r["parts_us_per_sim_ms"]))
    for part in parts:
        cells = [f"{r['parts_us_per_sim_ms'].get(part, 0.0):.1f} | "
                 f"{r['parts_scaled_us_per_sim_ms'].get(part, 0.0):.1f}" for _, r in columns]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    lines.append("| **total** | " + " | ".join(
        f"{r['profiled_us_per_sim_ms']:.1f} | {r['wall_us_per_sim_ms']:.1f}" for _, r in columns)
        + " |")
    lines += ["", "Real time factor without the profiler: " + ", ".join(
        f"{h} {r['realtime_factor']:.1f}x" for h, r in columns) + "."]
    return "\n".join(lines) + "\n"


def profile_baseline(src: Path, terrain: str, steps: int) -> list[dict]:
    """This script's profile of the code in ``src``, in a child process importing it."""
    command = [sys.executable, str(Path(__file__).resolve()), "--json", "--steps", str(steps),
               "--terrain", terrain]
    done = subprocess.run(command, env={**os.environ, "PYTHONPATH": str(Path(src).resolve())},
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the baseline profile failed in {src}:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--terrain", default="mixed")
    parser.add_argument("--baseline", type=Path, default=None, metavar="SRC",
                        help="a source tree of another version, profiled beside this one")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # the child
    parser.add_argument("--out-dir", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if args.steps < 10:
        parser.error("--steps must be >= 10")
    before = (profile_baseline(args.baseline, args.terrain, args.steps) if args.baseline
              else None)
    results = [profile(env_id, args.terrain, args.steps)
               for env_id in ("QuadImpact-v0", "QuadImpactEvents-v0")]
    if args.json:
        print(json.dumps(results))
        return
    text = markdown(results, before)
    print(text)
    with atomic_path(args.out_dir / "profile_env.json", suffix=".json") as tmp:
        tmp.write_text(json.dumps({"after": results, "before": before}, indent=1))
    with atomic_path(args.out_dir / "profile_env.md", suffix=".md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
