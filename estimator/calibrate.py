"""Calibrate the filter from no-load data: noise levels and the threshold T_thr.

``quadimpact-calibrate DATASET [--model extended] [--out FILE]``

Uses only quantities a real robot logs (measured torque, encoder state), never the
simulator's true current:

* the residual r = T_m - T_p is a smooth model error plus white driver noise; at 1 kHz the
  model error barely changes from one tick to the next, so cov(r[k], r[k+1]) is its variance
  and var(r) - cov(r[k], r[k+1]) the driver noise's;
* measurement noise sigma_m: that driver-noise std (the paper: "estimated based on the
  accuracy of the motor driver");
* process noise sigma_p: the model-error std (the paper: "estimated based on the accuracy of
  the ANN model"). Reading the process noise instead as the per-tick random walk of the
  model error, var(r[k] - r[k-1]) - 2 var(noise), comes out negative at 1 kHz: sigma_p would
  be set by a numerical floor rather than by the data (see docs/estimator.md), so the
  paper's rule is used;
* threshold: the filter is run over every leg's whole no-load record and T_thr is the largest
  |T_f - T_p| seen (the paper's Table II rule), times a safety margin;
* state-dependent threshold (``--state-threshold``): T_thr = T_0 + sum_m c_m |x_m - x0_m|
  over the model inputs after the angles (see ``STATE_FEATURES``), a linear programme:
  with ``--quantile 1`` the envelope of margin * |T_f - T_p| over every no-load sample (so,
  like the paper's rule, no calibration sample exceeds it) that is lowest on average over
  those samples; with a quantile q < 1 the linear quantile regression of margin * |T_f -
  T_p| at q (a share 1 - q of the no-load samples lies above it, per joint). Where the
  robot moves gently the threshold stays low, where the model's error is larger (fast
  swings, a lurching body) it rises;
* ``--quantile q`` also replaces the fixed rule's maximum by the q-quantile. On a walking
  robot's no-load data the largest gaps are rare outliers (the max rule put T_thr at 9-13
  N*m on 10^6 samples), and the env's target allows 2 % of free swing ticks flagged.

Datasets with a ``usable`` mask (the walking robot's) are filtered whole in time, through
their contacts, and only their usable samples count.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linprog

from estimator.ann import TorqueModel, dataset_inputs, load_model, pretrained_path
from estimator.body import BODY_FEATURES, REST_FEATURES
from estimator.dataset import NoLoadDataset, concatenate, file_sha256, load_dataset
from estimator.fileio import atomic_path
from estimator.ukf import FilterParams, KalmanTorqueFilter

THRESHOLD_MARGIN = 1.1
# Inputs a state-dependent threshold may grow with. Not ddq: an impact decelerates the leg
# at once, so a threshold that grew with |ddq| would rise with the very impact it must see.
STATE_FEATURES = ("dq_hip", "dq_knee", *BODY_FEATURES)
LP_MAX_ROWS = 150_000  # samples in the envelope's programme (the largest gaps always kept)
QR_MAX_ROWS = 40_000  # samples in the quantile regression (a random subset)


def residuals(model: TorqueModel | Any, dataset: NoLoadDataset) -> tuple[np.ndarray, np.ndarray]:
    """(T_p, T_m - T_p), each (ticks, legs, 2) N*m, in time order."""
    shape = dataset.arrays["q"].shape
    inputs = dataset_inputs(dataset, model.metadata["input_set"]).reshape(shape[:-1] + (-1,))
    tp = model.predict_torque(inputs)
    tm = dataset.arrays["measured_current"] * model.torque_per_amp
    return tp, tm - tp


def noise_levels(residual: np.ndarray, floor: float = 1e-4,
                 usable: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_p, sigma_m) per joint, N*m, from residuals (ticks, legs, 2); with ``usable``
    (ticks, legs) only usable samples (and pairs of them) count."""
    if usable is None:
        usable = np.ones(residual.shape[:2], bool)
    pair = usable[1:] & usable[:-1]
    r = residual - residual[usable].mean(axis=0)
    var = (r[usable] ** 2).mean(axis=0)
    lag1 = (r[1:] * r[:-1])[pair].mean(axis=0)
    noise_var = np.maximum(var - lag1, floor**2)
    model_var = np.maximum(lag1, floor**2)
    return np.sqrt(model_var), np.sqrt(noise_var)


def filter_gap(
    tp: np.ndarray, tm: np.ndarray, params: FilterParams
) -> np.ndarray:
    """|T_f - T_p| over a record (ticks, legs, 2), filter started at T_p[0], continuous."""
    kf = KalmanTorqueFilter(params, batch_shape=tp.shape[1:-1])
    kf.reset(tp[0])
    gap = np.empty_like(tp)
    for k in range(tp.shape[0]):
        kf.predict(tp[k] - tp[k - 1] if k else 0.0)
        kf.update(tm[k])
        gap[k] = np.abs(kf.x - tp[k])
    return gap


def threshold_features(model: TorqueModel | Any, inputs: np.ndarray,
                       allowed: tuple[str, ...] = STATE_FEATURES) -> np.ndarray:
    """|x_m - x0_m| for the model inputs after the angles, (..., n_inputs - 2); columns
    not in ``allowed`` are 0 (they get no slope)."""
    names = list(model.metadata["input_names"])[2:]
    rest = dict(zip(BODY_FEATURES, REST_FEATURES, strict=True))
    origin = np.array([rest.get(name, 0.0) for name in names])
    keep = np.array([name in allowed for name in names])
    return np.abs(inputs[..., 2:] - origin) * keep


def envelope(features: np.ndarray, gap: np.ndarray, rng: np.random.Generator,
             max_rows: int = LP_MAX_ROWS) -> tuple[float, np.ndarray]:
    """(T_0, slopes (k,)) of the lowest-on-average linear envelope T_0 + features @ slopes
    >= gap over samples ``features`` (n, k) >= 0 and ``gap`` (n,), all terms >= 0."""
    n, k = features.shape
    used = np.flatnonzero(features.any(axis=0))
    if n > max_rows:  # the largest gaps bind; keep them and a random rest
        top = np.argsort(gap)[-max_rows // 2:]
        rest = rng.choice(np.setdiff1d(np.arange(n), top), max_rows - top.size, replace=False)
        rows = np.concatenate([top, rest])
    else:
        rows = np.arange(n)
    x = features[np.ix_(rows, used)]
    scale = x.max(axis=0) + 1e-12  # well-conditioned columns
    xs = x / scale
    cost = np.concatenate([[1.0], features[:, used].mean(axis=0) / scale])
    a_ub = -np.hstack([np.ones((rows.size, 1)), xs])
    solution = linprog(cost, A_ub=a_ub, b_ub=-gap[rows], bounds=(0, None), method="highs")
    if not solution.success:
        raise RuntimeError(f"state-dependent threshold: the linear programme failed "
                           f"({solution.message})")
    slopes = np.zeros(k)
    slopes[used] = solution.x[1:] / scale
    # The programme saw a subset: lift T_0 so that every sample is under the envelope.
    base = max(float(solution.x[0]), float(np.max(gap - features @ slopes)))
    return base, slopes


def quantile_plane(features: np.ndarray, gap: np.ndarray, quantile: float,
                   rng: np.random.Generator, max_rows: int = QR_MAX_ROWS
                   ) -> tuple[float, np.ndarray]:
    """(T_0, slopes (k,)) >= 0 of the linear quantile regression of ``gap`` (n,) on
    ``features`` (n, k) at ``quantile`` (pinball loss, as a linear programme)."""
    from scipy import sparse

    n, k = features.shape
    used = np.flatnonzero(features.any(axis=0))
    rows = rng.choice(n, max_rows, replace=False) if n > max_rows else np.arange(n)
    x = features[np.ix_(rows, used)]
    scale = x.max(axis=0) + 1e-12
    m, j = rows.size, used.size
    eye = sparse.identity(m, format="csr")
    a_eq = sparse.hstack([np.ones((m, 1)), x / scale, eye, -eye], format="csr")
    cost = np.concatenate([np.zeros(1 + j), np.full(m, quantile), np.full(m, 1.0 - quantile)])
    solution = linprog(cost, A_eq=a_eq, b_eq=gap[rows], bounds=(0, None), method="highs")
    if not solution.success:
        raise RuntimeError(f"state-dependent threshold: the quantile regression failed "
                           f"({solution.message})")
    slopes = np.zeros(k)
    slopes[used] = solution.x[1:1 + j] / scale
    return float(solution.x[0]), slopes


def calibrate(model: TorqueModel, dataset: NoLoadDataset, margin: float = THRESHOLD_MARGIN,
              state_threshold: bool = False, seed: int = 0, quantile: float = 1.0):
    """Calibrated ``FilterParams`` and a summary (Table II figures, noise estimates).

    ``quantile`` 1 is the paper's max rule; below 1 the thresholds are the gap's quantile
    (see the module docstring)."""
    if not 0.5 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0.5, 1], got {quantile}")

    def rule(values: np.ndarray) -> np.ndarray:  # per joint: the max, or the quantile
        return values.max(axis=0) if quantile == 1.0 else np.quantile(values, quantile, axis=0)

    stride = dataset.metadata.get("config", {}).get("record_stride", 1)
    if stride != 1:
        raise ValueError(f"calibration needs every control tick; the dataset keeps 1 in {stride}")
    usable = dataset.usable if dataset.usable is not None else np.ones(dataset.segment.shape,
                                                                       bool)
    if not usable.any():
        raise ValueError("the dataset has no usable (no-load) samples")
    tp, r = residuals(model, dataset)
    sigma_p, sigma_m = noise_levels(r, usable=usable)
    provisional = FilterParams(tuple(sigma_p), tuple(sigma_m), threshold=(0.0, 0.0))
    gap = filter_gap(tp, tp + r, provisional)[usable]  # (n_usable, 2)
    threshold = margin * rule(gap)
    slopes = None
    summary: dict[str, Any] = {}
    if state_threshold:
        shape = dataset.arrays["q"].shape
        inputs = dataset_inputs(dataset, model.metadata["input_set"]).reshape(
            shape[:-1] + (-1,))[usable]
        features = threshold_features(model, inputs)
        rng = np.random.default_rng(seed)
        if quantile == 1.0:
            rows = [envelope(features, margin * gap[:, j], rng) for j in range(2)]
        else:
            rows = [quantile_plane(features, margin * gap[:, j], quantile, rng)
                    for j in range(2)]
        fixed_mean = threshold.copy()
        threshold = np.array([base for base, _ in rows])
        slopes = tuple(tuple(row.tolist()) for _, row in rows)
        state_mean = threshold + np.stack([features @ row for _, row in rows], axis=1).mean(0)
        summary["state_threshold"] = {
            "features": list(model.metadata["input_names"][2:]),
            "allowed": list(STATE_FEATURES),
            "mean_threshold": state_mean.tolist(),
            "fixed_threshold": fixed_mean.tolist(),
            "unit": "N*m",
        }
    params = FilterParams(tuple(sigma_p), tuple(sigma_m), tuple(threshold),
                          threshold_slopes=slopes)
    summary.update({
        "table_ii": {
            "hip_min": float(gap[..., 0].min()), "hip_max": float(gap[..., 0].max()),
            "knee_min": float(gap[..., 1].min()), "knee_max": float(gap[..., 1].max()),
            "unit": "N*m",
        },
        "raw_residual_max": np.abs(r[usable]).max(axis=0).tolist(),
        # The raw-residual baseline's threshold (no filter), by the same rule as T_thr.
        "raw_residual_threshold": (margin * rule(np.abs(r[usable]))).tolist(),
        "raw_residual_std": r[usable].std(axis=0).tolist(),
        "steady_gain": KalmanTorqueFilter(params).gain_steady_state.tolist(),
        "margin": margin,
        "quantile": quantile,
        "n_usable": int(usable.sum()),
    })
    return params, summary


def write_calibration(out: Path, params: FilterParams, summary: dict, model_path: Path,
                      dataset: NoLoadDataset, dataset_sha256: list[str]) -> None:
    """The calibration file ``load_calibration`` reads (written whole or not at all)."""
    record = {
        "filter": params.to_dict(),
        "summary": summary,
        "model_sha256": file_sha256(model_path),
        "dataset_sha256": dataset_sha256,
        "dataset_seed": dataset.metadata.get("config", {}).get("seed"),
        "control_rate_hz": dataset.metadata.get("control_rate_hz"),
        "units": "N*m",
    }
    with atomic_path(out, suffix=".json") as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, nargs="+",
                        help="no-load datasets (quadimpact-collect, quadimpact-collect-walking)")
    parser.add_argument("--model", default="extended",
                        help="shipped model name or a model file path")
    parser.add_argument("--out", type=Path, default=None,
                        help="default: <model>.calibration.<rate>hz.json beside the model "
                             "file (the datasets' control rate)")
    parser.add_argument("--margin", type=float, default=THRESHOLD_MARGIN)
    parser.add_argument("--state-threshold", action="store_true",
                        help="a state-dependent threshold (linear envelope) instead of a fixed "
                             "one")
    parser.add_argument("--quantile", type=float, default=1.0,
                        help="1: the paper's max rule; q < 1: thresholds at the gap's "
                             "q-quantile (a share 1 - q of no-load ticks above, per joint)")
    args = parser.parse_args(argv)
    model_path = Path(args.model) if args.model.endswith(".npz") else pretrained_path(args.model)
    model = load_model(model_path)
    datasets = [load_dataset(path) for path in args.dataset]
    rates = {float(d.metadata.get("control_rate_hz") or 1000.0) for d in datasets}
    if len(rates) != 1:
        parser.error(f"the datasets were collected at different control rates "
                     f"{sorted(rates)} Hz; calibrate one rate at a time")
    dataset = concatenate(datasets)
    params, summary = calibrate(model, dataset, args.margin, args.state_threshold,
                                quantile=args.quantile)
    out = args.out or model_path.with_name(f"{model_path.stem}.calibration.{rates.pop():g}hz.json")
    write_calibration(out, params, summary, model_path, dataset,
                      [file_sha256(path) for path in args.dataset])
    t = summary["table_ii"]
    print(f"sigma_p = {np.round(params.sigma_process, 4).tolist()} N*m, "
          f"sigma_m = {np.round(params.sigma_measurement, 4).tolist()} N*m, "
          f"steady gain {np.round(summary['steady_gain'], 4).tolist()}")
    print(f"no-load |T_f - T_p|: hip {t['hip_min']:.4f}..{t['hip_max']:.4f}, "
          f"knee {t['knee_min']:.4f}..{t['knee_max']:.4f} N*m -> T_thr = "
          f"{np.round(params.threshold, 4).tolist()} N*m")
    if params.threshold_slopes is not None:
        state = summary["state_threshold"]
        print(f"state-dependent: mean T_thr over the no-load samples "
              f"{np.round(state['mean_threshold'], 4).tolist()} N*m against the fixed rule's "
              f"{np.round(state['fixed_threshold'], 4).tolist()}; slopes "
              f"{[np.round(row, 4).tolist() for row in params.threshold_slopes]}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
