"""Calibrate the generalized-momentum observer (``estimator.momentum``) on walking data, and
score it.

    python -m estimator_lab.momentum_calibration --control-hz 500 [--steps 120]
    python -m estimator_lab.momentum_calibration --control-hz 500 --evaluate [--seeds 5000 5003]

Data: the walking env ``QuadImpactFlat-v0`` (difficulty 1, the env's default sensors, nominal
physics) on the training course seeds ``--seeds`` (default 1000..1019, never the test seeds
of ``agents.rollout.TEST_SEED_BASE``), each with the ``zero`` action (the nominal trot) and
with ``random`` actions (uniform in the action box, a fresh draw every env step, seeded from
the course seed as ``estimator_lab.in_env`` does), ``--steps`` env steps or until the episode
ends. The env runs the cheap ``oracle``; the observer runs offline over the recorded readings
exactly as the env would run it (reset on the settle block's first tick, then block by block
of the env's step), so one collection serves every gain.

Threshold rule (per joint, per rate): T_thr = ``MARGIN`` x the ``QUANTILE`` quantile of |r|
over the *truly free* swing ticks (``estimator_lab.in_env.free_swing``: the gait commands
swing and no link of the leg touches anything, ``leg_normal`` >= 1 N, within +-15 ms), all
legs pooled. 0.999 x 1.1: the 0.999 quantile bounds the flag rate on free swing near 0.1 %
on data like the calibration's, and the 10 % margin covers what 20 courses do not sample
(another course, a stronger random draw); a larger quantile would be set by a handful of
ticks.

Gain: for each of ``GAINS`` the threshold is set by the rule and the any-link contact F1 is
measured on the same training episodes; the file records the study and ships the gain of the
best F1 (the one the observer uses by default at that rate). ``--compare`` also records the
study of the hip's specific force with and without alpha x r (``hip_alpha``).

``--evaluate`` scores the shipped calibration on other seeds (test-like ones the calibration
never saw), flat and mixed terrain, zero and random actions, and prints a JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from estimator.momentum import CALIBRATION_PREFIX, MomentumObserver, calibration_path
from estimator.protocol import RobotDescription
from estimator_lab.in_env import (
    FREE_MARGIN_MS,
    RANDOM_ACTION_SALT,
    confusion,
    f1_agreement,
    free_swing,
    ms_to_ticks,
)

QUANTILE = 0.999
MARGIN = 1.1
CONTACT_N = 1.0  # N on any link of the leg: a true contact
GAINS = (50.0, 100.0, 150.0, 200.0, 300.0, 400.0)
TRAINING_SEEDS = (1000, 1020)
MODELS_DIR = Path(__file__).resolve().parents[1] / "estimator" / "models"


def collect(seeds: range, control_hz: float, steps: int, groups=("zero", "random"),
            env_id: str = "QuadImpactFlat-v0") -> list[dict]:
    """Recorded episodes: the sensor blocks the env's estimator would see, with the truth
    (``leg_normal``) and the commanded swing per tick."""
    import gymnasium as gym

    # The recording needs no estimator in the loop: the cheap oracle.
    env = gym.make(f"quadenv:{env_id}", difficulty=1.0, control_hz=float(control_hz),
                   estimator="oracle")
    episodes = []
    try:
        for seed in seeds:
            for group in groups:
                episodes.append(_episode(env, seed, group, steps))
    finally:
        env.close()
    return episodes


def _episode(env, seed: int, group: str, steps: int) -> dict:
    env.reset(seed=seed)
    base = env.unwrapped
    settle, _ = base.last_block
    size = env.action_space.shape[0]
    rng = np.random.default_rng([RANDOM_ACTION_SALT, seed])
    blocks, swing, legs = [settle.sensor_block(truth=False)], [base.last_swing], \
        [settle.leg_normal]
    for _ in range(steps):
        action = np.zeros(size) if group == "zero" else rng.uniform(-1.0, 1.0, size)
        _, _, terminated, truncated, _ = env.step(action)
        record, _ = base.last_block
        blocks.append(record.sensor_block(truth=False))
        swing.append(base.last_swing)
        legs.append(record.leg_normal)
        if terminated or truncated:
            break
    geometry = base.robot.geometry
    return {"seed": seed, "group": group, "first": settle.first_sensor_block(),
            "blocks": blocks, "n_settle": settle.q.shape[0],
            "robot": RobotDescription(base.robot.hip_offsets, geometry.link1, geometry.link2),
            "swing": np.concatenate(swing), "leg": np.concatenate(legs)}


def replay(observer: MomentumObserver, episode: dict) -> tuple[np.ndarray, np.ndarray]:
    """(residual (T, 4, 2), detected (T, 4)) over the episode's ticks as the env runs it
    (tick 0 resets the observer; its residual is 0)."""
    observer.reset(episode["first"], episode["robot"])
    residual, detected = [np.zeros((1, 4, 2))], [np.zeros((1, 4), bool)]
    for i, block in enumerate(episode["blocks"]):
        estimate = observer.run(block.ticks(1) if i == 0 else block)
        residual.append(estimate.detail.residual)
        detected.append(estimate.detected)
    return np.concatenate(residual), np.concatenate(detected)


def scored(episode: dict) -> slice:
    """The ticks scored: after the settle block (the robot stood)."""
    return slice(episode["n_settle"], None)


def free_residuals(episodes: list[dict], residuals: list[np.ndarray], control_hz: float
                   ) -> np.ndarray:
    """|r| on the truly free swing ticks, (n, 2) N*m, legs pooled."""
    margin = ms_to_ticks(FREE_MARGIN_MS, control_hz)
    out = []
    for ep, r in zip(episodes, residuals, strict=True):
        cut = scored(ep)
        free = free_swing(ep["swing"][cut], ep["leg"][cut] >= CONTACT_N, margin)
        out.append(np.abs(r[cut][free]))
    return np.concatenate(out)


def threshold_rule(free: np.ndarray) -> np.ndarray:
    return MARGIN * np.quantile(free, QUANTILE, axis=0)


def score(episodes: list[dict], detections: list[np.ndarray], control_hz: float) -> dict:
    """Pooled any-link contact F1, agreement and the flag rate on truly free swing."""
    margin = ms_to_ticks(FREE_MARGIN_MS, control_hz)
    counts = np.zeros(4, int)
    flagged = free_total = 0
    for ep, det in zip(episodes, detections, strict=True):
        cut = scored(ep)
        truth = ep["leg"][cut] >= CONTACT_N
        counts += confusion(det[cut], truth).sum(axis=0)
        free = free_swing(ep["swing"][cut], truth, margin)
        flagged += int(np.sum(det[cut] & free))
        free_total += int(np.sum(free))
    f1, agreement = f1_agreement(counts)
    return {"f1": f1, "agreement": agreement,
            "free_swing_flagged": flagged / free_total if free_total else None,
            "free_swing_ticks": free_total, "ticks": int(counts.sum())}


def study(episodes: list[dict], control_hz: float, gain: float, hip_alpha: bool = True
          ) -> dict:
    observer = MomentumObserver(control_hz=control_hz, gain=gain, threshold=(np.inf, np.inf),
                                hip_alpha=hip_alpha)
    residuals = [replay(observer, ep)[0] for ep in episodes]
    free = free_residuals(episodes, residuals, control_hz)
    threshold = threshold_rule(free)
    detections = [np.any(np.abs(r) > threshold, axis=-1) for r in residuals]
    return {"gain": gain, "hip_alpha": hip_alpha, "threshold": threshold.tolist(),
            "free_q50": np.quantile(free, 0.5, axis=0).tolist(),
            "free_q99": np.quantile(free, 0.99, axis=0).tolist(),
            "free_ticks": int(free.shape[0]), **score(episodes, detections, control_hz)}


def calibrate(control_hz: float, seeds: range, steps: int, compare: bool = False) -> dict:
    episodes = collect(seeds, control_hz, steps)
    rows = [study(episodes, control_hz, gain) for gain in GAINS]
    best = max(rows, key=lambda row: row["f1"])
    out = {
        "estimator": "momentum-observer",
        "control_hz": control_hz,
        "gain": best["gain"],
        "threshold": best["threshold"],
        "hip_alpha": True,
        "rule": f"threshold per joint = {MARGIN} x quantile {QUANTILE} of |r| on truly free "
                f"swing ticks (commanded swing, no leg_normal >= {CONTACT_N} N within "
                f"+-{FREE_MARGIN_MS:g} ms), legs pooled; gain = the best any-link contact F1 "
                f"of {list(GAINS)} 1/s on the same episodes",
        "data": {"env": "QuadImpactFlat-v0", "difficulty": 1.0, "sensors": "SensorParams()",
                 "seeds": [seeds.start, seeds.stop], "groups": ["zero", "random"],
                 "steps": steps, "ticks": sum(len(ep["leg"]) - ep["n_settle"]
                                              for ep in episodes),
                 "free_swing_tick_legs": best["free_ticks"]},
        "gain_study": rows,
        "command": f"python -m estimator_lab.momentum_calibration --control-hz {control_hz:g} "
                   f"--steps {steps} --seeds {seeds.start} {seeds.stop}"
                   + (" --compare" if compare else ""),
    }
    if compare:
        out["hip_alpha_study"] = [study(episodes, control_hz, best["gain"], hip_alpha=False)]
    return out


def evaluate(control_hz: float, seeds: range, steps: int) -> dict:
    """The shipped calibration on ``seeds``: per terrain x group, F1, free-swing flag rate,
    and the observer's time per block of the env's step."""
    results = {}
    observer = MomentumObserver(control_hz=control_hz)
    timing = []
    for env_id in ("QuadImpactFlat-v0", "QuadImpact-v0"):
        for group in ("zero", "random"):
            episodes = collect(seeds, control_hz, steps, groups=(group,), env_id=env_id)
            detections = []
            for ep in episodes:
                start = time.perf_counter()
                detections.append(replay(observer, ep)[1])
                timing.append((time.perf_counter() - start) / len(ep["blocks"]))
            results[f"{env_id}/{group}"] = score(episodes, detections, control_hz)
    results["us_per_block"] = 1e6 * float(np.median(timing))
    results["gain"], results["threshold"] = observer.gain, observer.threshold.tolist()
    return results


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--control-hz", type=float, default=500.0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seeds", type=int, nargs=2, default=TRAINING_SEEDS,
                        metavar=("FIRST", "STOP"))
    parser.add_argument("--compare", action="store_true",
                        help="also study hip_alpha=False at the chosen gain")
    parser.add_argument("--evaluate", action="store_true",
                        help="score the shipped calibration on --seeds instead")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    seeds = range(*args.seeds)
    if args.evaluate:
        calibration_path(args.control_hz)
        print(json.dumps(evaluate(args.control_hz, seeds, args.steps)))
        return
    from agents.rollout import TEST_SEED_BASE

    if seeds.stop > TEST_SEED_BASE:
        raise SystemExit(f"calibration seeds must stay below the test seeds {TEST_SEED_BASE}")
    result = calibrate(args.control_hz, seeds, args.steps, args.compare)
    out = args.out or MODELS_DIR / f"{CALIBRATION_PREFIX}{args.control_hz:g}hz.json"
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: result[k] for k in ("gain", "threshold")}))


if __name__ == "__main__":
    main()
