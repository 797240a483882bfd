"""What each input and each data source buys the no-load torque model (issue 11, item 2).

    python -m estimator_lab.ablation --hung data/hung_train.npz --walking data/walking_train.npz
        --test data/hung_test.npz data/walking_test.npz [--epochs 60] [--out results/estimator]

Trains the paper's 6 x 26 tanh MLP on each row's inputs and data with the same budget
(epochs, seed) and scores it on held-out no-load samples (the test files' usable samples),
against the simulator's true current: MSE (A^2), and the residual k_t (i_true - i_pred) in
N*m, RMS and p99 per joint, which is what the detection threshold has to sit above.

Rows: the paper's inputs (q, dq) and the extended ones (+ ddq) on the hung robot's data;
the extended inputs on hung + walking data (data alone); the body inputs (+ the IMU's
per-leg features) on hung + walking data (the moving body as an input). Writes
``ablation.json`` and ``ablation.md`` to ``--out``.

    python -m estimator_lab.ablation --windows [--seconds 4] [--seed 99] [--control-hz 500]

checks the acceleration input before any network is blamed: PyBullet's exact fixed-base
inverse dynamics, fed the encoder readings of the default sensors and an acceleration
differenced over n ticks (backward, as the estimator has it, or ending one tick later,
aligned with the current it explains), against the true current of fresh hung swings, at
``--control-hz`` (default the envs' rate; a tick is 2 ms at 500 Hz, 1 ms at 1 kHz). The
training rows use the data they are given, at the rate it was collected at.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from estimator.ann import TorqueModel, dataset_inputs
from estimator.dataset import NoLoadDataset, concatenate, load_dataset
from estimator.fileio import atomic_path
from estimator.train import TrainConfig, train

ROWS = (
    ("paper", ("hung",), "q, dq (the paper's p_r); hung robot"),
    ("extended", ("hung",), "q, dq, ddq; hung robot"),
    ("extended", ("hung", "walking"), "q, dq, ddq; hung + walking robot"),
    ("body", ("hung", "walking"), "q, dq, ddq + IMU body features; hung + walking robot"),
)


def score(model: TorqueModel, data: NoLoadDataset) -> dict:
    """Accuracy on the usable samples against the true current, A^2 and N*m."""
    usable = data.flat_usable()
    predicted = model.predict_current(dataset_inputs(data, model.metadata["input_set"])[usable])
    err = data.flat("current")[usable] - predicted
    torque = np.abs(err) * model.torque_per_amp
    return {
        "n_samples": int(usable.sum()),
        "mse_a2": float(np.mean(err**2)),
        "rms_nm": np.sqrt(np.mean(torque**2, axis=0)).tolist(),
        "p99_nm": np.percentile(torque, 99, axis=0).tolist(),
        "max_nm": torque.max(axis=0).tolist(),
    }


def run(sources: dict[str, NoLoadDataset], tests: dict[str, NoLoadDataset],
        config: TrainConfig, log=print) -> list[dict]:
    rows = []
    for input_set, parts, label in ROWS:
        start = time.perf_counter()
        data = concatenate([sources[p] for p in parts])
        model, summary = train(data, replace(config, inputs=input_set), log=lambda *_: None)
        row = {"inputs": input_set, "data": list(parts), "label": label,
               "epochs_run": summary["epochs_run"], "train_seconds": summary["train_seconds"],
               "n_train": summary["n_train"],
               "test": {name: score(model, test) for name, test in tests.items()}}
        rows.append(row)
        log(f"{label}: " + "; ".join(
            f"{name} MSE {r['mse_a2']:.2e} A^2, p99 hip/knee {r['p99_nm'][0]:.3f}/"
            f"{r['p99_nm'][1]:.3f} N*m" for name, r in row["test"].items())
            + f" ({time.perf_counter() - start:.0f} s)")
    return rows


def markdown(rows: list[dict], command: str) -> str:
    tests = list(rows[0]["test"])
    head = "| inputs; data | " + " | ".join(
        f"{t}: MSE (A²) | {t}: hip RMS / p99 (N·m) | {t}: knee RMS / p99 (N·m)" for t in tests)
    lines = [f"`{command}`\n", head + " |", "|" + "---|" * (1 + 3 * len(tests))]
    for row in rows:
        cells = []
        for t in tests:
            r = row["test"][t]
            cells += [f"{r['mse_a2']:.2e}", f"{r['rms_nm'][0]:.3f} / {r['p99_nm'][0]:.3f}",
                      f"{r['rms_nm'][1]:.3f} / {r['p99_nm'][1]:.3f}"]
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def acceleration_windows(seconds: float, seed: int, windows=(1, 2, 4, 6, 8, 16),
                         control_hz: float | None = None) -> list[dict]:
    """Exact inverse dynamics on the readings with ddq over n ticks at ``control_hz``
    (default the envs' rate): current RMS / p99 (A). The first 0.1 s is skipped."""
    from estimator_lab.collect import CollectionConfig, collect, wide_range
    from estimator_lab.inverse_dynamics import InverseDynamicsModel
    from quadenv.rates import CONTROL_RATE_HZ

    control_hz = CONTROL_RATE_HZ if control_hz is None else control_hz
    data = collect(wide_range(CollectionConfig(seconds=seconds, seed=seed)),
                   control_hz=control_hz)
    q, dq, current = data.arrays["q"], data.arrays["dq"], data.arrays["current"]
    idm, rows, dt = InverseDynamicsModel(), [], 1.0 / control_hz
    skip = int(round(0.1 * control_hz))
    for n in windows:
        for aligned in (False, True):
            shift = int(aligned)
            ddq = np.zeros_like(dq)
            ddq[n:len(dq) - shift] = (dq[n + shift:] - dq[shift:len(dq) - n]) / (n * dt)
            inputs = np.concatenate([q, dq, ddq], -1)[skip:-2]
            err = np.abs(idm.predict_current(inputs) - current[skip:-2])
            rows.append({"window": n, "aligned": aligned,
                         "rms_a": np.sqrt((err**2).mean(axis=(0, 1))).tolist(),
                         "p99_a": np.percentile(err, 99, axis=(0, 1)).tolist()})
    idm.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    if argv is None:
        import sys

        argv = sys.argv[1:]
    if "--windows" in argv:
        sub = argparse.ArgumentParser(description="the acceleration window check")
        sub.add_argument("--windows", action="store_true")
        sub.add_argument("--seconds", type=float, default=4.0)
        sub.add_argument("--seed", type=int, default=99)
        sub.add_argument("--control-hz", type=float, default=None,
                         help="rate of the swings, Hz (default the envs')")
        args = sub.parse_args(argv)
        print("| ddq over n ticks | hip RMS / p99 (A) | knee RMS / p99 (A) |\n|---|---|---|")
        for row in acceleration_windows(args.seconds, args.seed, control_hz=args.control_hz):
            name = f"{row['window']}{' (aligned)' if row['aligned'] else ''}"
            print(f"| {name} | {row['rms_a'][0]:.3f} / {row['p99_a'][0]:.3f} | "
                  f"{row['rms_a'][1]:.3f} / {row['p99_a'][1]:.3f} |")
        return
    parser.add_argument("--hung", type=Path, nargs="+", required=True)
    parser.add_argument("--walking", type=Path, nargs="+", required=True)
    parser.add_argument("--test", type=Path, nargs="+", required=True)
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--batch-size", type=int, default=4096)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/estimator"))
    args = parser.parse_args(argv)
    sources = {"hung": concatenate([load_dataset(p) for p in args.hung]),
               "walking": concatenate([load_dataset(p) for p in args.walking])}
    tests = {p.stem: load_dataset(p) for p in args.test}
    config = TrainConfig(max_epochs=args.epochs, patience=args.epochs, seed=args.seed,
                         batch_size=args.batch_size)
    start = time.perf_counter()
    rows = run(sources, tests, config)
    command = (f"python -m estimator_lab.ablation --hung {' '.join(p.name for p in args.hung)} "
               f"--walking {' '.join(p.name for p in args.walking)} --test "
               f"{' '.join(p.name for p in args.test)} --epochs {args.epochs} "
               f"--batch-size {args.batch_size}")
    payload = {"command": command, "epochs": args.epochs, "seed": args.seed, "rows": rows,
               "wall_seconds": time.perf_counter() - start}
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "ablation.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
    text = markdown(rows, command)
    with atomic_path(args.out / "ablation.md") as tmp:
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
