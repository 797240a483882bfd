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
  be set by a numerical floor rather than by the data (see README), so the paper's rule is
  used;
* threshold: the filter is run over every leg's whole no-load record and T_thr is the largest
  |T_f - T_p| seen (the paper's Table II rule), times a safety margin.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from estimator.ann import TorqueModel, dataset_inputs, load_model, pretrained_path
from estimator.dataset import NoLoadDataset, file_sha256, load_dataset
from estimator.fileio import atomic_path
from estimator.ukf import FilterParams, KalmanTorqueFilter

THRESHOLD_MARGIN = 1.1


def residuals(model: TorqueModel | Any, dataset: NoLoadDataset) -> tuple[np.ndarray, np.ndarray]:
    """(T_p, T_m - T_p), each (ticks, legs, 2) N*m, in time order."""
    shape = dataset.arrays["q"].shape
    inputs = dataset_inputs(dataset, model.metadata["input_set"]).reshape(shape[:-1] + (-1,))
    tp = model.predict_torque(inputs)
    tm = dataset.arrays["measured_current"] * model.torque_per_amp
    return tp, tm - tp


def noise_levels(residual: np.ndarray, floor: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_p, sigma_m) per joint, N*m, from residuals (ticks, legs, 2)."""
    r = residual - residual.mean(axis=0)
    var = (r**2).mean(axis=(0, 1))
    lag1 = (r[1:] * r[:-1]).mean(axis=(0, 1))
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


def calibrate(model: TorqueModel, dataset: NoLoadDataset, margin: float = THRESHOLD_MARGIN):
    """Calibrated ``FilterParams`` and a summary (Table II figures, noise estimates)."""
    stride = dataset.metadata.get("config", {}).get("record_stride", 1)
    if stride != 1:
        raise ValueError(f"calibration needs every control tick; the dataset keeps 1 in {stride}")
    tp, r = residuals(model, dataset)
    sigma_p, sigma_m = noise_levels(r)
    provisional = FilterParams(tuple(sigma_p), tuple(sigma_m), threshold=(0.0, 0.0))
    gap = filter_gap(tp, tp + r, provisional)
    threshold = margin * gap.max(axis=(0, 1))
    params = FilterParams(tuple(sigma_p), tuple(sigma_m), tuple(threshold))
    summary = {
        "table_ii": {
            "hip_min": float(gap[..., 0].min()), "hip_max": float(gap[..., 0].max()),
            "knee_min": float(gap[..., 1].min()), "knee_max": float(gap[..., 1].max()),
            "unit": "N*m",
        },
        "raw_residual_max": np.abs(r).max(axis=(0, 1)).tolist(),
        "raw_residual_std": r.std(axis=(0, 1)).tolist(),
        "steady_gain": KalmanTorqueFilter(params).gain_steady_state.tolist(),
        "margin": margin,
    }
    return params, summary


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, help="no-load dataset (quadimpact-collect)")
    parser.add_argument("--model", default="extended",
                        help="shipped model name or a model file path")
    parser.add_argument("--out", type=Path, default=None,
                        help="default: <model>.calibration.json beside the model file")
    parser.add_argument("--margin", type=float, default=THRESHOLD_MARGIN)
    args = parser.parse_args(argv)
    model_path = Path(args.model) if args.model.endswith(".npz") else pretrained_path(args.model)
    model = load_model(model_path)
    dataset = load_dataset(args.dataset)
    params, summary = calibrate(model, dataset, args.margin)
    out = args.out or model_path.with_name(model_path.stem + ".calibration.json")
    record = {
        "filter": params.to_dict(),
        "summary": summary,
        "model_sha256": file_sha256(model_path),
        "dataset_sha256": file_sha256(args.dataset),
        "dataset_seed": dataset.metadata.get("config", {}).get("seed"),
        "units": "N*m",
    }
    with atomic_path(out, suffix=".json") as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
    t = summary["table_ii"]
    print(f"sigma_p = {np.round(params.sigma_process, 4).tolist()} N*m, "
          f"sigma_m = {np.round(params.sigma_measurement, 4).tolist()} N*m, "
          f"steady gain {np.round(summary['steady_gain'], 4).tolist()}")
    print(f"no-load |T_f - T_p|: hip {t['hip_min']:.4f}..{t['hip_max']:.4f}, "
          f"knee {t['knee_min']:.4f}..{t['knee_max']:.4f} N*m -> T_thr = "
          f"{np.round(params.threshold, 4).tolist()} N*m")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
