"""The no-load dataset file: per-tick, per-leg samples plus the metadata of how they were made.

A ``.npz`` holding arrays of shape (ticks, 4, 2) = (tick, leg, [hip, knee]):

=================  =========  =====================================================
name               unit       meaning
=================  =========  =====================================================
q, dq              rad, rad/s encoder angles and velocities (the paper's p_r)
ddq                rad/s^2    (dq[k] - dq[k-n]) / (n dt), the encoder acceleration over
                              n = metadata ``accel_window`` ticks (1 if absent)
q_des, dq_des      rad, rad/s desired joint state from the trajectory (p_d; optional)
ddq_des            rad/s^2    desired joint acceleration from the trajectory (optional)
commanded_torque   N*m        PD torque asked of the driver
current            A          true motor current
measured_current   A          the driver's noisy reading (the ANN's training target)
measured_torque    N*m        T_m = torque per amp * measured_current
=================  =========  =====================================================

plus ``segment`` (ticks, 4) trajectory ids, ``kind`` (ticks, 4) segment kinds and a JSON
``metadata`` string (seed, motor, noise, gains, control rate, URDF hash). Two optional arrays:
``body`` (ticks, 4, 4), the IMU's per-leg features (``estimator.body``), and ``usable``
(ticks, 4) bool, False where a sample is not no-load (a walking robot's leg near a contact)
and must not train or calibrate the model; records stay whole in time, so the filter can run
through them. Only numpy is needed to read it, so the estimator side never imports the
simulator.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimator.fileio import save_npz

ARRAY_NAMES = (
    "q", "dq", "ddq", "q_des", "dq_des", "ddq_des", "commanded_torque",
    "current", "measured_current", "measured_torque",
)
OPTIONAL_ARRAYS = ("q_des", "dq_des", "ddq_des")  # the hung collector's trajectory targets
REQUIRED_ARRAYS = tuple(n for n in ARRAY_NAMES if n not in OPTIONAL_ARRAYS)


@dataclass
class NoLoadDataset:
    """In-memory no-load dataset; see the module docstring for the arrays."""

    arrays: dict[str, np.ndarray]
    segment: np.ndarray
    kind: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    body: np.ndarray | None = None  # (ticks, 4, 4) IMU features; None: not recorded
    usable: np.ndarray | None = None  # (ticks, 4) bool; None: every sample is no-load

    @property
    def n_ticks(self) -> int:
        return int(self.segment.shape[0])

    @property
    def n_samples(self) -> int:
        """Number of (tick, leg) samples."""
        return int(self.segment.size)

    def flat(self, name: str) -> np.ndarray:
        """Array ``name`` flattened over (tick, leg): shape (n_samples, 2)."""
        return self.arrays[name].reshape(-1, 2)

    def flat_body(self) -> np.ndarray:
        """The per-leg IMU features flattened over (tick, leg): (n_samples, 4)."""
        if self.body is None:
            raise ValueError("this dataset has no IMU features ('body'); collect it again with "
                             "a collector that records the IMU")
        return self.body.reshape(-1, self.body.shape[-1])

    def flat_usable(self) -> np.ndarray:
        """Which flattened samples are no-load: (n_samples,) bool."""
        if self.usable is None:
            return np.ones(self.n_samples, bool)
        return self.usable.reshape(-1)

    def flat_segments(self) -> np.ndarray:
        """A trajectory id per flattened sample, unique across legs: (n_samples,)."""
        legs = self.segment.shape[1]
        return (self.segment * legs + np.arange(legs)).reshape(-1)

    @property
    def torque_per_amp(self) -> float:
        motor = self.metadata["motor"]
        return float(motor["torque_constant"] * motor["gear_ratio"])


ACCEL_WINDOW = 4  # ticks: the best window measured for 14-bit encoders at 1 kHz (docs/estimator.md)
ACCEL_WINDOW_RATE_HZ = 1000.0  # the rate ``ACCEL_WINDOW`` was measured at


def accel_window_at(control_hz: float) -> int:
    """``ACCEL_WINDOW``'s span in time (4 ms) as ticks at ``control_hz``: 4 at 1 kHz, 2 at
    500 Hz (at least 1)."""
    return max(1, round(ACCEL_WINDOW * control_hz / ACCEL_WINDOW_RATE_HZ))


def window_acceleration(dq: np.ndarray, window: int, dt: float) -> np.ndarray:
    """(dq[k] - dq[k-n]) / (n dt) along axis 0 of ``dq`` (T, ...) rad/s -> rad/s^2, the
    estimator's acceleration input; the first n ticks difference over what there is (0 at
    tick 0)."""
    dq = np.asarray(dq, dtype=float)
    if not 1 <= window <= 4:
        raise ValueError(f"window must be 1..4 ticks, got {window}")
    out = np.zeros_like(dq)
    for k in range(1, min(window, dq.shape[0])):
        out[k] = (dq[k] - dq[0]) / (k * dt)
    out[window:] = (dq[window:] - dq[:-window]) / (window * dt)
    return out


def save_dataset(dataset: NoLoadDataset, path: Path) -> None:
    """Write atomically: a crash never leaves a half-written file at ``path``."""
    save_npz(
        path,
        compressed=True,
        **dataset.arrays,
        segment=dataset.segment,
        kind=dataset.kind,
        metadata=np.array(json.dumps(dataset.metadata)),
        **({} if dataset.body is None else {"body": dataset.body}),
        **({} if dataset.usable is None else {"usable": dataset.usable}),
    )


def load_dataset(path: Path) -> NoLoadDataset:
    """Read a dataset file, checking that every array is there with a consistent shape."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no dataset at {path}; make one with `quadimpact-collect --out {path}`"
        )
    with np.load(path, allow_pickle=False) as data:
        missing = [n for n in (*REQUIRED_ARRAYS, "segment", "kind", "metadata")
                   if n not in data]
        if missing:
            raise ValueError(f"{path} is not a no-load dataset: missing arrays {missing}")
        arrays = {n: data[n] for n in ARRAY_NAMES if n in data}
        segment, kind = data["segment"], data["kind"]
        metadata = json.loads(str(data["metadata"]))
        body = data["body"] if "body" in data else None
        usable = data["usable"] if "usable" in data else None
    ticks = segment.shape[0]
    for name, arr in arrays.items():
        if arr.shape != (ticks, segment.shape[1], 2):
            raise ValueError(
                f"{path}: array {name!r} has shape {arr.shape}, expected ({ticks}, "
                f"{segment.shape[1]}, 2)"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{path}: array {name!r} contains NaN or inf")
    if body is not None and (body.shape[:2] != segment.shape or not np.all(np.isfinite(body))):
        raise ValueError(f"{path}: 'body' must be finite with shape ({ticks}, "
                         f"{segment.shape[1]}, n), got {body.shape}")
    if usable is not None and usable.shape != segment.shape:
        raise ValueError(f"{path}: 'usable' must have shape {segment.shape}, got {usable.shape}")
    return NoLoadDataset(arrays=arrays, segment=segment, kind=kind, metadata=metadata,
                         body=body, usable=None if usable is None else usable.astype(bool))


def concatenate(datasets: list[NoLoadDataset]) -> NoLoadDataset:
    """Datasets one after the other in time (segment ids kept apart). Body features are kept
    only when every dataset has them; ``metadata`` is the first's, with the parts listed."""
    if not datasets:
        raise ValueError("concatenate needs at least one dataset")
    if len(datasets) == 1:
        return datasets[0]
    segments, offset = [], 0
    for d in datasets:
        segments.append(d.segment + offset)
        offset = int(segments[-1].max()) + 1
    with_body = all(d.body is not None for d in datasets)
    metadata = dict(datasets[0].metadata)
    metadata["parts"] = [d.metadata.get("kind", "?") for d in datasets]
    return NoLoadDataset(
        arrays={n: np.concatenate([d.arrays[n] for d in datasets]) for n in ARRAY_NAMES
                if all(n in d.arrays for d in datasets)},
        segment=np.concatenate(segments),
        kind=np.concatenate([d.kind.astype("U10") for d in datasets]),
        metadata=metadata,
        body=np.concatenate([d.body for d in datasets]) if with_body else None,
        usable=np.concatenate([d.usable if d.usable is not None
                               else np.ones(d.segment.shape, bool) for d in datasets]),
    )


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
