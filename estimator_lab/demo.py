"""A two-minute tour: fresh no-load data, the shipped ANNs' accuracy, and a few impacts.

``quadimpact-demo [--seconds 5] [--episodes 4]``

1. Collects ``--seconds`` of never-seen no-load swings (hung robot) and prints the shipped
   models' current-prediction accuracy next to the figures they shipped with and the paper's.
2. Runs ``--episodes`` seeded contact episodes (swings into the ground and obstacles) and
   prints, per leg, when PyBullet saw the contact and when the default estimator flagged it.

The no-load swings of 1. run at 1 kHz, the rate the shipped models were trained and scored
at (their shipped figures are of that rate); the contact episodes of 2. at the envs' rate
(``quadenv.rates.CONTROL_RATE_HZ``), the estimator at that tick, the times in ms.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from estimator.ann import accuracy, load_pretrained
from estimator.pipeline import ImpactEstimator
from estimator_lab.collect import CollectionConfig, collect, swings_only, wide_range
from estimator_lab.scenarios import run_scenario
from quadenv.rates import CONTROL_RATE_HZ, LEGACY_CONTROL_HZ
from quadenv.robot import LEG_NAMES

DEMO_SEED = 4242
PAPER_MSE, PAPER_MAX = 1.18e-3, 0.1208  # A^2, A (paper Sec. V.A)


def ann_accuracy(seconds: float) -> None:
    start = time.perf_counter()
    config = swings_only(CollectionConfig(seconds=seconds, seed=DEMO_SEED))
    # Each model on swings like its own held-out set: paper and extended on the exact state
    # with a one-tick acceleration, body through the env's sensors over the env's range.
    exact = collect(config, sensors=None, accel_window=1, control_hz=LEGACY_CONTROL_HZ)
    read = collect(swings_only(wide_range(config)), control_hz=LEGACY_CONTROL_HZ)
    print(f"collected 2 x {exact.n_samples} fresh no-load samples in "
          f"{time.perf_counter() - start:.1f} s (0 contact points)")
    print(f"{'model':10s} {'MSE (A^2)':>11s} {'shipped':>11s} {'paper':>9s} "
          f"{'p99 |err| (A)':>14s} {'max |err| (A)':>14s}")
    for name in ("paper", "extended", "body"):
        model = load_pretrained(name)
        acc = accuracy(model, read if name == "body" else exact, model.metadata["input_set"])
        shipped = model.metadata["training_summary"]["heldout"]["mse_true"]
        print(f"{name:10s} {acc['mse_true']:11.3e} {shipped:11.3e} {PAPER_MSE:9.2e} "
              f"{acc['p99_abs_true']:14.4f} {acc['max_abs_true']:14.4f}")
    print(f"(errors against the simulator's true current; paper max error {PAPER_MAX} A)")


def impacts(episodes: int, control_hz: float = CONTROL_RATE_HZ) -> None:
    print(f"\n{'episode':>8s} {'leg':>4s} {'contact at (ms)':>16s} {'detected at (ms)':>17s}"
          f"   ({control_hz:g} Hz)")
    for i in range(episodes):
        ep = run_scenario(DEMO_SEED + i, "contact", control_hz=control_hz)
        tick_ms = 1000.0 * ep.time_step
        # The default estimator in the paper's swing lifecycle (its fixed threshold there),
        # at the episode's tick (that rate's calibration).
        est = ImpactEstimator.from_pretrained(mode="swing", dt=ep.time_step)
        est.reset(ep.q[0], ep.dq[0], body=ep.body[0])
        detected_at = np.full(4, -1)
        for t in range(ep.q.shape[0]):
            res = est.step(ep.q[t], ep.dq[t], ep.measured_current[t], ep.body[t])
            detected_at = np.where((detected_at < 0) & res.detected, t, detected_at)
        for leg, name in enumerate(LEG_NAMES):
            touching = np.nonzero(ep.normal_force[:, leg] >= 1.0)[0]
            onset = f"{touching[0] * tick_ms:g}" if touching.size else "none"
            found = f"{detected_at[leg] * tick_ms:g}" if detected_at[leg] >= 0 else "none"
            print(f"{ep.seed:8d} {name:>4s} {onset:>16s} {found:>17s}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--episodes", type=int, default=3)
    args = parser.parse_args(argv)
    ann_accuracy(args.seconds)
    impacts(args.episodes)


if __name__ == "__main__":
    main()
