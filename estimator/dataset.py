"""The no-load dataset file: per-tick, per-leg samples plus the metadata of how they were made.

A ``.npz`` holding arrays of shape (ticks, 4, 2) = (tick, leg, [hip, knee]):

=================  =========  =====================================================
name               unit       meaning
=================  =========  =====================================================
q, dq              rad, rad/s encoder angles and velocities (the paper's p_r)
ddq                rad/s^2    (dq[k] - dq[k-1]) / dt, the encoder acceleration
q_des, dq_des      rad, rad/s desired joint state from the trajectory (p_d)
ddq_des            rad/s^2    desired joint acceleration from the trajectory
commanded_torque   N*m        PD torque asked of the driver
current            A          true motor current
measured_current   A          the driver's noisy reading (the ANN's training target)
measured_torque    N*m        T_m = torque per amp * measured_current
=================  =========  =====================================================

plus ``segment`` (ticks, 4) trajectory ids, ``kind`` (ticks, 4) segment kinds and a JSON
``metadata`` string (seed, motor, noise, gains, control rate, URDF hash). Only numpy is needed
to read it, so the estimator side never imports the simulator.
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


@dataclass
class NoLoadDataset:
    """In-memory no-load dataset; see the module docstring for the arrays."""

    arrays: dict[str, np.ndarray]
    segment: np.ndarray
    kind: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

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

    def flat_segments(self) -> np.ndarray:
        """A trajectory id per flattened sample, unique across legs: (n_samples,)."""
        legs = self.segment.shape[1]
        return (self.segment * legs + np.arange(legs)).reshape(-1)

    @property
    def torque_per_amp(self) -> float:
        motor = self.metadata["motor"]
        return float(motor["torque_constant"] * motor["gear_ratio"])


def save_dataset(dataset: NoLoadDataset, path: Path) -> None:
    """Write atomically: a crash never leaves a half-written file at ``path``."""
    save_npz(
        path,
        compressed=True,
        **dataset.arrays,
        segment=dataset.segment,
        kind=dataset.kind,
        metadata=np.array(json.dumps(dataset.metadata)),
    )


def load_dataset(path: Path) -> NoLoadDataset:
    """Read a dataset file, checking that every array is there with a consistent shape."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no dataset at {path}; make one with `quadimpact-collect --out {path}`"
        )
    with np.load(path, allow_pickle=False) as data:
        missing = [n for n in (*ARRAY_NAMES, "segment", "kind", "metadata") if n not in data]
        if missing:
            raise ValueError(f"{path} is not a no-load dataset: missing arrays {missing}")
        arrays = {n: data[n] for n in ARRAY_NAMES}
        segment, kind = data["segment"], data["kind"]
        metadata = json.loads(str(data["metadata"]))
    ticks = segment.shape[0]
    for name, arr in arrays.items():
        if arr.shape != (ticks, segment.shape[1], 2):
            raise ValueError(
                f"{path}: array {name!r} has shape {arr.shape}, expected ({ticks}, "
                f"{segment.shape[1]}, 2)"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{path}: array {name!r} contains NaN or inf")
    return NoLoadDataset(arrays=arrays, segment=segment, kind=kind, metadata=metadata)


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
