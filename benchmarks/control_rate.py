"""What a 500 Hz control tick would give: speed, physics, and the estimator recalibrated.

    python benchmarks/control_rate.py [--rates 1000 500] [--walking-episodes 40]
                                      [--episodes 6] [--steps 200] [--out results/control_rate]

Per control rate (physics at the same rate: one PyBullet step per control tick), one after
the other in this run, every rate through the same procedure:

1. speed: ``QuadImpact-v0`` (mixed, 50 m course, estimator on, zero action), real-time
   factor (simulated s per wall s);
2. physics: the nominal gait (zero action) on the same held-out courses per terrain:
   success, falls, distance;
3. the estimator recalibrated at that rate: walking no-load data collected at the rate
   (``estimator_lab.walking``, the shipped calibration's recipe, margin 15 ms), calibrated
   as the shipped one was (state-dependent threshold at the 0.995 quantile); the network
   is kept (its inputs are physical units; its acceleration windows keep their 4 ms span).
   Then in the env at that rate, uniform random actions and the zero action on the mixed
   course: F1 against PyBullet's contact on any link of the leg, the share of truly free
   swing ticks flagged, the touchdown delay (median, p95) in ms, and the misses.

The 1 kHz row is recalibrated the same way (not the shipped calibration), so the two rates
differ only in the rate. At 500 Hz a 25 ms policy step is 12.5 ticks; the policy runs at
41.7 Hz (12 ticks, 24 ms) there. Writes ``OUT/results.{json,md}`` and the calibrations.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.rollout import TEST_SEED_BASE
from estimator.fileio import atomic_path
from quadenv.terrain import TERRAIN_KINDS

QUANTILE = 0.995
FREE_MARGIN_S = 0.015  # s either side of a truly free swing tick (15 ticks at 1 kHz)


def margin_ticks(control_hz: float) -> int:
    """``FREE_MARGIN_S`` in ticks at the rate: the walking data's and the free-swing margin."""
    return max(1, round(FREE_MARGIN_S * control_hz))


def speed(control_hz: float, steps: int = 300) -> float:
    from quadenv.env import QuadImpactEnv, step_rates

    env = QuadImpactEnv(terrain="mixed", course_length=50.0, **step_rates(control_hz))
    env.reset(seed=0)
    action = np.zeros(12)
    for _ in range(20):
        env.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    factor = steps * env.dt / (time.perf_counter() - start)
    env.close()
    return factor


def nominal(control_hz: float, episodes: int) -> dict[str, dict]:
    """The zero action on ``episodes`` held-out courses per terrain."""
    from quadenv.env import QuadImpactEnv, step_rates

    out = {}
    for terrain in TERRAIN_KINDS:
        env = QuadImpactEnv(terrain=terrain, channel="none", **step_rates(control_hz))
        success, falls, distance = [], [], []
        for i in range(episodes):
            _, info = env.reset(seed=TEST_SEED_BASE + i)
            start = info["x_position"]
            for _ in range(int(round(20.0 / env.dt))):
                _, _, terminated, truncated, info = env.step(np.zeros(12))
                if terminated or truncated:
                    break
            success.append(info["is_success"])
            falls.append(bool(info["fall"]))
            distance.append(info["x_position"] - start)
        env.close()
        out[terrain] = {"success": float(np.mean(success)), "falls": float(np.mean(falls)),
                        "distance_m": float(np.mean(distance))}
    return out


def recalibrate(control_hz: float, episodes: int, out: Path) -> Path:
    """Walking no-load data at the rate, calibrated like the shipped calibration."""
    from estimator.ann import load_model, pretrained_path
    from estimator.calibrate import calibrate, write_calibration
    from estimator_lab.walking import WalkingConfig, collect_walking

    margin = margin_ticks(control_hz)
    dataset = collect_walking(WalkingConfig(episodes=episodes, seed=0, margin_ticks=margin,
                                            control_hz=control_hz))
    model_path = pretrained_path("body")
    params, summary = calibrate(load_model(model_path), dataset, state_threshold=True,
                                quantile=QUANTILE)
    path = out / f"body.calibration.{int(control_hz)}hz.json"
    write_calibration(path, params, summary, model_path, dataset, [])
    return path


def detection(control_hz: float, calibration: Path, episodes: int, steps: int) -> dict:
    """The recalibrated estimator in the env at the rate: zero and random actions, mixed."""
    from estimator_lab.in_env import (
        CONTACT_THRESHOLD,
        confusion,
        f1_agreement,
        free_swing,
        run_episode,
        touchdown_delays,
    )
    from quadenv.env import QuadImpactEnv, step_rates

    env = QuadImpactEnv(terrain="mixed", estimator_calibration=str(calibration),
                        **step_rates(control_hz))
    margin = margin_ticks(control_hz)
    dt_ms = 1000.0 / control_hz
    out = {}
    for group in ("zero", "random"):
        counts, flagged, free, delays, misses = np.zeros(4, int), 0, 0, [], 0
        for i in range(episodes):
            ep = run_episode(env, group, TEST_SEED_BASE + i, steps)
            truth = ep["leg"] >= CONTACT_THRESHOLD
            counts += confusion(ep["flag"], truth).sum(axis=0)
            mask = free_swing(ep["swing"], truth, margin)
            flagged += int((ep["flag"] & mask).sum())
            free += int(mask.sum())
            for leg in range(4):
                d, m = touchdown_delays(ep["flag"][:, leg], truth[:, leg], dt_ms)
                delays += d
                misses += m
        f1, _ = f1_agreement(counts)
        out[group] = {
            "f1": f1, "free_swing_flagged": flagged / free if free else None,
            "delay_median_ms": float(np.median(delays)) if delays else None,
            "delay_p95_ms": float(np.percentile(delays, 95)) if delays else None,
            "miss_rate": misses / (misses + len(delays)) if delays or misses else None,
            "touchdowns": len(delays) + misses}
    env.close()
    return out


def markdown(rows: dict, args: argparse.Namespace) -> str:
    rates = " ".join(f"{r:g}" for r in args.rates)
    lines = ["# Control rate: 1 kHz against 500 Hz", "",
             f"`python benchmarks/control_rate.py --rates {rates} "
             f"--walking-episodes {args.walking_episodes} --episodes {args.episodes} "
             f"--steps {args.steps}`. Physics at the control rate; the estimator recalibrated "
             "at each rate by the same recipe (walking no-load data, state-dependent threshold "
             f"at the {QUANTILE} quantile), the network kept. Detection on the mixed course, "
             "truth = contact on any link of the leg.", "",
             "| rate | real-time factor | nominal success / falls (flat, steps, obstacles, "
             "mixed) | F1 zero / random | free swing flagged zero / random | touchdown delay "
             "median / p95, random (ms) | misses, random |",
             "|---|---|---|---|---|---|---|"]
    for rate, row in rows.items():
        nom = ", ".join(f"{v['success']:.2f}/{v['falls']:.2f}" for v in row["nominal"].values())
        z, r = row["detection"]["zero"], row["detection"]["random"]

        def pct(x):
            return "-" if x is None else f"{100 * x:.1f} %"

        lines.append(
            f"| {rate} Hz | {row['realtime']:.1f}x | {nom} | {z['f1']:.3f} / {r['f1']:.3f} | "
            f"{pct(z['free_swing_flagged'])} / {pct(r['free_swing_flagged'])} | "
            f"{r['delay_median_ms']:.0f} / {r['delay_p95_ms']:.0f} | {pct(r['miss_rate'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 500.0])
    parser.add_argument("--walking-episodes", type=int, default=40)
    parser.add_argument("--episodes", type=int, default=6, help="courses per cell")
    parser.add_argument("--steps", type=int, default=200, help="policy steps per episode")
    parser.add_argument("--out", type=Path, default=Path("results/control_rate"))
    args = parser.parse_args(argv)
    if min(args.walking_episodes, args.episodes, args.steps) < 1:
        parser.error("--walking-episodes, --episodes and --steps must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    start, rows = time.perf_counter(), {}
    for rate in args.rates:
        calibration = recalibrate(rate, args.walking_episodes, args.out)
        rows[int(rate)] = {"realtime": speed(rate), "nominal": nominal(rate, args.episodes),
                           "detection": detection(rate, calibration, args.episodes,
                                                  args.steps),
                           "calibration": calibration.name}
        print(json.dumps({int(rate): rows[int(rate)]}, indent=1), flush=True)
    text = markdown(rows, args) + f"\nWall time {time.perf_counter() - start:.0f} s.\n"
    print(text)
    with atomic_path(args.out / "results.json") as tmp:
        tmp.write_text(json.dumps(rows, indent=2))
    with atomic_path(args.out / "results.md") as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    main()
