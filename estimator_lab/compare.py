"""Every registered contact estimator on the offline trot-speed swings, and its cost per tick,
side by side in one run (issue 32).

    quadimpact-compare-estimators [--estimators ann-ukf ann-ukf:mode=swing ...]
                                  [--control-hz 500]
                                  [--trot-contact-episodes 60] [--trot-soft-episodes 60]
                                  [--trot-free-episodes 260] [--out results/estimators/offline]

The swings are ``quadimpact-report``'s trot-speed sets (``estimator_lab.scenarios``: the hung
robot's legs swing 0.15-0.30 s into rigid ground and obstacles, onto compliant ground, or
through free air), the same seeds. Every estimator runs through ``estimator.protocol``:
reset on an episode's first tick, then run over all its ticks, in its own default mode
(continuous for the built-ins; ``ann-ukf:mode=swing`` is the paper's lifecycle); the
detection metrics (recall, false alarms per 1000 free
swings, delay from the first tick with >= 1 N of true force, the true force at detection)
and force metrics (per-contact Spearman of |F| against the true foot force) are the
report's (``estimator_lab.report.detection_metrics``, ``force_metrics``). Targets (issue 32,
trot speed): recall >= 0.99, <= 1 false alarm per 1000 free swings, delay median <= 2 ms.

Cost: the median wall time of ``run`` over blocks of ``--block-ticks`` ticks (the event
env's sub-block is 3 at 500 Hz, QuadImpact-v0's step 12) of recorded readings, per tick,
every estimator timed in turn in one process (interleaved rounds, so a shared machine's
load falls on all alike). Writes ``results.json`` and ``results.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from estimator.fileio import write_results
from estimator.protocol import ContactTruth, RobotDescription, SensorBlock
from estimator.registry import estimator_names, make_estimator
from estimator_lab.report import Batch, detection_metrics, force_metrics, simulate
from quadenv.rates import CONTROL_RATE_HZ

# ann-ukf twice: the envs' continuous mode, and the paper's swing lifecycle (its filter started
# at liftoff, stopped at the first detection), which ``quadimpact-report`` scores.
DEFAULT_ESTIMATORS = ("ann-ukf", "ann-ukf:mode=swing", "raw-residual", "inverse-dynamics",
                      "momentum-observer", "momentum-hybrid", "oracle")
TARGETS = {"recall": (0.99, ">="), "false_alarms_per_1000": (1.0, "<="),
           "delay_ms_median": (2.0, "<=")}
CONTACT_SETS = ("trot_contact", "trot_soft")


def episode_block(batch: Batch, e: int) -> tuple[SensorBlock, RobotDescription]:
    """Episode ``e`` of ``batch`` as the protocol's readings (with the scenario's any-link
    normal force as the truth) and robot."""
    ep = batch.episodes[e]
    if ep.gyro is None:
        raise ValueError("the scenarios lack the IMU's readings; re-run them")
    n = batch.q.shape[1]
    pad = n - ep.gyro.shape[0]  # Batch.stack repeats an episode's last tick

    def padded(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) if pad else a

    normal = batch.normal_force[e]
    block = SensorBlock(batch.q[e], batch.dq[e], batch.measured_current[e], padded(ep.gyro),
                        padded(ep.accel), ContactTruth(normal, normal))
    return block, RobotDescription(ep.hip_offsets)


def parse_spec(spec: str) -> tuple[str, dict]:
    """``NAME`` or ``NAME:OPTION=VALUE[,OPTION=VALUE]`` (values JSON, else strings) as
    (registered name, options): e.g. ``ann-ukf:mode=swing``, the paper's swing lifecycle."""
    name, _, rest = spec.partition(":")
    options = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"{spec!r}: options are OPTION=VALUE, got {item!r}")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    return name, options


def build(spec: str, control_hz: float):
    name, options = parse_spec(spec)
    return make_estimator(name, control_hz, options or None)


def run_estimator(spec: str, batch: Batch, control_hz: float) -> dict[str, np.ndarray]:
    """``detected`` (E, T, 4) and ``force`` (E, T, 4) N of estimator ``spec`` (a
    ``parse_spec`` string) on ``batch``."""
    estimator = build(spec, control_hz)
    detected, force = [], []
    for e in range(batch.q.shape[0]):
        block, robot = episode_block(batch, e)
        estimator.reset(block.ticks(0, 1), robot)
        out = estimator.run(block)
        detected.append(out.detected)
        force.append(out.force_magnitude)
    return {"detected": np.stack(detected), "force": np.stack(force)}


def time_estimators(names: list[str], batch: Batch, control_hz: float, block_ticks: int,
                    rounds: int = 7, blocks: int = 40) -> dict[str, float]:
    """Median µs per tick of each estimator's ``run`` on blocks of ``block_ticks`` ticks of
    ``batch``'s first episode, interleaved over ``rounds``."""
    block, robot = episode_block(batch, 0)
    chunks = [block.ticks(1 + k * block_ticks, 1 + (k + 1) * block_ticks)
              for k in range(min(blocks, (block.n_ticks - 1) // block_ticks))]
    estimators = {name: build(name, control_hz) for name in names}
    samples: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(rounds):
        for name, estimator in estimators.items():
            estimator.reset(block.ticks(0, 1), robot)
            start = time.perf_counter()
            for chunk in chunks:
                estimator.run(chunk)
            samples[name].append((time.perf_counter() - start) / (len(chunks) * block_ticks))
    return {name: 1e6 * float(np.median(values)) for name, values in samples.items()}


def compare(names: list[str], counts: dict[str, int], control_hz: float,
            block_ticks: int, log=print) -> dict:
    batches, sim_seconds = simulate(counts, log, control_hz)
    free = batches["trot_free"]
    rows: dict = {}
    for name in names:
        start = time.perf_counter()
        free_out = run_estimator(name, free, control_hz)
        rows[name] = {}
        for kind in CONTACT_SETS:
            if kind not in batches:
                continue
            out = run_estimator(name, batches[kind], control_hz)
            row = detection_metrics(batches[kind], out, free, free_out)
            row.update(force_metrics(batches[kind], out))
            rows[name][kind] = row
            log(f"  [{kind}] {name}: recall {row['recall']:.3f}, FA/1000 "
                f"{row['false_alarms_per_1000']:.1f}, delay {row['delay_ms_median']:.0f} ms, "
                f"rho per contact {row['spearman_per_contact_median']:.2f}")
        log(f"    ({time.perf_counter() - start:.0f} s)")
    cost = time_estimators(names, free, control_hz, block_ticks)
    return {"control_hz": float(control_hz), "counts": counts, "block_ticks": block_ticks,
            "simulation_seconds": sim_seconds, "estimators": rows, "us_per_tick": cost}


def met(value: float, bound: float, op: str) -> bool:
    return bool(np.isfinite(value) and (value >= bound if op == ">=" else value <= bound))


def markdown(results: dict, command: str) -> str:
    rate, block = results["control_hz"], results["block_ticks"]
    lines = [
        "# Every contact estimator on the offline trot-speed swings\n",
        f"`{command}`: the hung robot's legs at trot speed (swings of 0.15-0.30 s) at "
        f"{rate:g} Hz, {results['counts']} episodes of four legs, the seeds of "
        "`quadimpact-report`; each estimator through the protocol in its default "
        "(continuous) mode. Delay: from the first tick with ≥ 1 N of true force. ρ: the "
        "median per-contact Spearman of |F| against the true foot force. Cost: µs of `run` "
        f"per tick over blocks of {block} ticks, the median of interleaved rounds in one "
        "process. Targets (issue 32): recall ≥ 0.99, ≤ 1 false alarm per 1000 free swings, "
        "delay median ≤ 2 ms.\n",
        "| estimator | set | recall | false alarms / 1000 | delay median / p95 (ms) | "
        "force at detection (N) | ρ per contact | contact-state F1 | µs / tick | targets |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for name, sets in results["estimators"].items():
        for kind, row in sets.items():
            ok = [met(row[key], *TARGETS[key]) for key in TARGETS]
            lines.append(
                f"| {name} | {kind} | {row['recall']:.3f} | "
                f"{row['false_alarms_per_1000']:.1f} | {row['delay_ms_median']:.0f} / "
                f"{row['delay_ms_p95']:.0f} | {row['force_at_detection_n_median']:.0f} | "
                f"{row['spearman_per_contact_median']:.2f} | {row['contact_state_f1']:.3f} | "
                f"{results['us_per_tick'][name]:.1f} | {sum(ok)}/{len(ok)} met |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--estimators", nargs="+", default=list(DEFAULT_ESTIMATORS),
                        help="registered estimators (estimator.registry), each NAME or "
                             "NAME:OPTION=VALUE[,...] (e.g. ann-ukf:mode=swing)")
    parser.add_argument("--control-hz", type=float, default=CONTROL_RATE_HZ)
    parser.add_argument("--trot-contact-episodes", type=int, default=60)
    parser.add_argument("--trot-soft-episodes", type=int, default=60)
    parser.add_argument("--trot-free-episodes", type=int, default=260)
    parser.add_argument("--block-ticks", type=int, default=12,
                        help="ticks per timed block (12: QuadImpact-v0's step at 500 Hz)")
    parser.add_argument("--out", type=Path, default=Path("results/estimators/offline"))
    args = parser.parse_args(argv)
    try:
        specs = [parse_spec(spec) for spec in args.estimators]
    except ValueError as error:
        parser.error(str(error))
    unknown = sorted({name for name, _ in specs} - set(estimator_names()))
    if unknown:
        parser.error(f"unknown estimators {unknown}; registered: {', '.join(estimator_names())}")
    if min(args.trot_free_episodes, args.block_ticks) < 1 or \
            args.trot_contact_episodes + args.trot_soft_episodes < 1:
        parser.error("need contact and free episodes and --block-ticks >= 1")
    counts = {"trot_contact": args.trot_contact_episodes, "trot_soft": args.trot_soft_episodes,
              "trot_free": args.trot_free_episodes}
    results = compare(args.estimators, counts, args.control_hz, args.block_ticks)
    command = ("quadimpact-compare-estimators --estimators " + " ".join(args.estimators)
               + f" --control-hz {args.control_hz:g} --trot-contact-episodes "
               f"{args.trot_contact_episodes} --trot-soft-episodes {args.trot_soft_episodes} "
               f"--trot-free-episodes {args.trot_free_episodes} --block-ticks "
               f"{args.block_ticks}")
    results["command"] = command
    text = markdown(results, command)
    write_results(args.out, results, text, indent=1)
    print(text)


if __name__ == "__main__":
    main()
