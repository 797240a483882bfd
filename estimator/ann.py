"""The no-load torque model: an MLP from joint state to motor current, with numpy inference.

The paper's network (Huynh & Bae, Sec. III): inputs p_r = [theta_H, theta_K, omega_H, omega_K]
(rad, rad/s), 6 hidden layers of 26 tanh neurons, 2 outputs (hip, knee motor current, A).
Inputs and outputs are standardised; the output layer is linear on the standardised scale
(the paper's "tan-sigmoid" output would bound the prediction to the training range).

Training lives in ``estimator.train`` (torch); this module needs only numpy, so it runs at
every control tick and on a real robot's logs. A model file is a ``.npz`` with the layer
weights, the normalisation and a JSON metadata string (inputs, data hash, motor constants).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from estimator.body import BODY_FEATURES
from estimator.dataset import NoLoadDataset
from estimator.fileio import save_npz

# Named input sets. "extended" adds the encoder's joint acceleration (dq[k] - dq[k-1]) / dt,
# which the instantaneous p_r cannot tell: under PD tracking the no-load current is mostly
# inertial, so p_r alone leaves an error of the size of M(q) ddq (see docs/estimator.md).
# "body" adds the IMU's per-leg features (estimator.body): on a walking robot the body's own motion
# loads the swing leg, which no hung-robot model can see.
INPUT_SETS: dict[str, tuple[str, ...]] = {
    "paper": ("q_hip", "q_knee", "dq_hip", "dq_knee"),
    "extended": ("q_hip", "q_knee", "dq_hip", "dq_knee", "ddq_hip", "ddq_knee"),
    "body": ("q_hip", "q_knee", "dq_hip", "dq_knee", "ddq_hip", "ddq_knee", *BODY_FEATURES),
}
PAPER_HIDDEN = (26, 26, 26, 26, 26, 26)
MODEL_DIR = "models"


def dataset_inputs(dataset: NoLoadDataset, input_set: str) -> np.ndarray:
    """Model inputs for every (tick, leg) sample: (n_samples, n_inputs)."""
    if input_set not in INPUT_SETS:
        raise ValueError(f"unknown input set {input_set!r}; choose from {sorted(INPUT_SETS)}")
    columns = [dataset.flat("q"), dataset.flat("dq")]
    if input_set in ("extended", "body"):
        columns.append(dataset.flat("ddq"))
    if input_set == "body":
        columns.append(dataset.flat_body())
    return np.concatenate(columns, axis=1)


def make_inputs(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray | None = None,
                body: np.ndarray | None = None) -> np.ndarray:
    """Stack joint state into model inputs: q, dq (and ddq) each (..., 2), body (..., 4)
    -> (..., 4, 6 or 10)."""
    parts = [np.asarray(q, dtype=float), np.asarray(dq, dtype=float)]
    if ddq is not None:
        parts.append(np.asarray(ddq, dtype=float))
    if body is not None:
        parts.append(np.asarray(body, dtype=float))
    return np.concatenate(parts, axis=-1)


@dataclass
class TorqueModel:
    """An exported MLP. ``weights[i]`` is (fan_in, fan_out), ``biases[i]`` is (fan_out,).

    ``predict_current`` maps inputs (..., n_inputs) to motor currents (..., 2) in A;
    ``predict_torque`` multiplies by the motor's joint torque per amp (N*m/A).
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    metadata: dict[str, Any]

    def __post_init__(self) -> None:
        self._check(source="TorqueModel")
        # Fold the normalisation into the first and last layers: fewer ops per tick.
        w0 = self.weights[0] / self.input_std[:, None]
        b0 = self.biases[0] - (self.input_mean / self.input_std) @ self.weights[0]
        wl = self.weights[-1] * self.output_std[None, :]
        bl = self.biases[-1] * self.output_std + self.output_mean
        weights, biases = [w0, *self.weights[1:-1], wl], [b0, *self.biases[1:-1], bl]
        self._layers = list(zip(weights, biases, strict=True))

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["input_names"])

    @property
    def n_inputs(self) -> int:
        return self.weights[0].shape[0]

    @property
    def torque_per_amp(self) -> float:
        """Joint torque per ampere of the motor this model was trained on, N*m/A."""
        motor = self.metadata["motor"]
        return float(motor["torque_constant"] * motor["gear_ratio"])

    def _check(self, source: str) -> None:
        n = len(self.weights)
        if n < 2 or len(self.biases) != n:
            raise ValueError(f"{source}: need >= 2 layers with one bias each, got {n} weights")
        fan_in = self.input_mean.shape[0]
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or w.shape[0] != fan_in or b.shape != (w.shape[1],):
                raise ValueError(
                    f"{source}: layer {i} has weight {w.shape} and bias {b.shape}; expected "
                    f"({fan_in}, k) and (k,)"
                )
            fan_in = w.shape[1]
        if fan_in != 2 or self.output_mean.shape != (2,) or self.output_std.shape != (2,):
            raise ValueError(f"{source}: the model must output 2 values (hip, knee), got {fan_in}")
        names = self.metadata.get("input_names")
        if names is None or len(names) != self.input_mean.shape[0]:
            raise ValueError(
                f"{source}: metadata input_names {names} does not match the model's "
                f"{self.input_mean.shape[0]} inputs"
            )
        if "motor" not in self.metadata:
            raise ValueError(f"{source}: metadata lacks the motor constants ('motor')")
        if np.any(self.input_std <= 0) or np.any(self.output_std <= 0):
            raise ValueError(f"{source}: normalisation std must be > 0")

    def predict_current(self, inputs: np.ndarray) -> np.ndarray:
        """Motor currents (..., 2), A, for inputs (..., n_inputs) in rad, rad/s (, rad/s^2)."""
        x = np.asarray(inputs, dtype=float)
        if x.shape[-1:] != (self.n_inputs,):
            raise ValueError(
                f"model inputs must have shape (..., {self.n_inputs}) = {self.input_names}; "
                f"got {x.shape}"
            )
        layers = self._layers
        if x.ndim == 1 or x.size < 64 * self.n_inputs:
            for w, b in layers[:-1]:
                x = np.tanh(x @ w + b)
            w, b = layers[-1]
            return x @ w + b
        # Large batches: work in place in one buffer per layer (same results, ~35 % faster).
        flat = x.reshape(-1, x.shape[-1])
        for w, b in layers[:-1]:
            h = np.matmul(flat, w)
            h += b
            flat = np.tanh(h, out=h)
        w, b = layers[-1]
        out = np.matmul(flat, w)
        out += b
        return out.reshape(x.shape[:-1] + (2,))

    def predict_torque(self, inputs: np.ndarray) -> np.ndarray:
        """No-load joint torques T_p (..., 2), N*m."""
        return self.predict_current(inputs) * self.torque_per_amp

    def save(self, path: Path) -> None:
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases)})
        save_npz(
            path,
            **arrays,
            input_mean=self.input_mean,
            input_std=self.input_std,
            output_mean=self.output_mean,
            output_std=self.output_std,
            metadata=np.array(json.dumps(self.metadata)),
        )


def load_model(path: Path, expect_inputs: tuple[str, ...] | None = None) -> TorqueModel:
    """Load a model file; a file that does not hold a consistent model raises ValueError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no torque model at {path}; train one with estimator.train")
    with np.load(path, allow_pickle=False) as data:
        keys = set(data.files)
        needed = {"w0", "b0", "input_mean", "input_std", "output_mean", "output_std", "metadata"}
        if not needed <= keys:
            raise ValueError(f"{path}: not a torque model file, missing {sorted(needed - keys)}")
        n = sum(1 for k in keys if k.startswith("w") and k[1:].isdigit())
        try:
            weights = [data[f"w{i}"] for i in range(n)]
            biases = [data[f"b{i}"] for i in range(n)]
        except KeyError as err:
            raise ValueError(f"{path}: layer arrays are incomplete ({err})") from None
        model_args = {k: data[k] for k in ("input_mean", "input_std", "output_mean", "output_std")}
        metadata = json.loads(str(data["metadata"]))
    try:
        model = TorqueModel(weights=weights, biases=biases, metadata=metadata, **model_args)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    if expect_inputs is not None and model.input_names != tuple(expect_inputs):
        raise ValueError(
            f"{path}: model inputs {model.input_names} do not match the expected {expect_inputs}"
        )
    return model


def pretrained_path(name: str = "paper") -> Path:
    """Path of a model shipped inside the package (``paper``, ``extended`` or ``body``)."""
    path = Path(str(resources.files("estimator") / MODEL_DIR / f"{name}.npz"))
    if not path.is_file():
        shipped = sorted(p.stem for p in path.parent.glob("*.npz"))
        raise FileNotFoundError(f"no shipped model {name!r}; shipped models: {shipped}")
    return path


def load_pretrained(name: str = "paper") -> TorqueModel:
    """Load a shipped model: ``paper`` (4 inputs, p_r), ``extended`` (p_r + ddq) or ``body``
    (p_r + ddq + the IMU's per-leg features)."""
    return load_model(pretrained_path(name), expect_inputs=INPUT_SETS.get(name))


def accuracy(model: TorqueModel, dataset: NoLoadDataset, input_set: str) -> dict[str, Any]:
    """Current-prediction accuracy on a dataset's usable samples, in A and A^2, per joint and
    overall.

    ``*_measured`` compares with the driver's noisy reading (what the paper could measure);
    ``*_true`` with the simulator's noise-free current.
    """
    usable = dataset.flat_usable()
    predicted = model.predict_current(dataset_inputs(dataset, input_set)[usable])
    out: dict[str, Any] = {"n_samples": int(predicted.shape[0])}
    for target in ("measured", "true"):
        ref = dataset.flat("measured_current" if target == "measured" else "current")[usable]
        err = predicted - ref
        out[f"mse_{target}"] = float(np.mean(err**2))
        out[f"mse_{target}_per_joint"] = np.mean(err**2, axis=0).tolist()
        out[f"max_abs_{target}"] = float(np.max(np.abs(err)))
        out[f"p99_abs_{target}"] = float(np.percentile(np.abs(err), 99))
    return out
