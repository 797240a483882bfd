"""The physics-plus-ANN hybrid (``momentum-hybrid``): the rigid-body momentum observer of
``estimator.momentum`` plus a small network for what the model lacks.

The observer's residual r (De Luca's, a first-order low-pass of gain K on tau_ext) is the
external joint torque only if the rigid-body model, the friction law and the torque
reading were exact. On *truly free* swing ticks (no link of the leg touches anything, so
tau_ext = 0) whatever r shows is the model's error: sensor noise (not learnable), and a
systematic part (lags, friction or inertia mismatch, the planar model's blind spots) that a
regression on the readings can predict. The hybrid

    r_c = r - clip(MLP(x), -c, c)

where x are per-leg inputs a real robot has (``CorrectionInputs``: q, dq, the measured
torque, the IMU's per-leg body features of ``estimator.body``, the changes of dq and of the
torque over the file's three lags, ``Correction.lags``: 1, 2 and 4 ticks at 500 Hz, 2, 4 and 8
at 1 kHz, so 2, 4 and 8 ms at both; and the leg; a file may hold some groups at 0,
``Correction.dropped``), the MLP is trained on the free-swing residuals of the training
seeds (``estimator_lab.hybrid_ablation train``), and c is the 0.999 quantile of the
free-swing |r| per joint: the correction never exceeds what the model's error was seen to
be, which bounds (it does not prevent) how much of a contact's torque it can cancel.

The dead band is recalibrated on the corrected free-swing residuals with the observer's
rule (1.1 x the 0.999 quantile), measured out of fold (each half of the training seeds
corrected by the network trained on the other half), so it does not rest on the network's
in-sample fit. The gain K and the input set are chosen together by the out-of-fold contact
F1 on the training seeds (``results/estimators/hybrid``). The shipped 500 Hz model:
K = 300 1/s (the lower noise floor moves the observer's noise-against-memory optimum from
200 to a faster K) and no measured-torque inputs: with them the network explains more of the
free-swing residual (55 / 65 % of its variance, hip / knee, against 37 / 38 %) but, fed a
contact's torque it never saw on free swing, it predicts large corrections in contact and
cancels part of the contact (a lower F1). What it learns rests mostly on the changes of dq
over the last ticks (the joint accelerations; q and dq alone explain 3-5 %), which points
to the observer's discretization and the velocity reading's lag rather than missing
rigid-body terms (a hypothesis the study does not test).

The shipped 1 kHz model, by the same recipe (the same training seeds and episodes recorded at
1 kHz, candidate K 300 / 400 / 600 1/s: the 1 kHz observer's calibrated 300 and faster
ones): K = 300 1/s, again without measured-torque inputs (out-of-fold F1 0.9838 against
0.9789 with them; 400: 0.9817 / 0.9813; 600: 0.9683 / 0.9641; the plain observer at 300:
0.9795), dead band 3.06 / 0.91 N*m (the observer's 4.27 / 1.27). Its lags are 2 / 4 / 8
ticks, the 500 Hz model's times; the same ticks (1 / 2 / 4) scored 0.98382 against 0.98385,
a tie, so the times were kept. Its input study differs from 500 Hz: dropping the changes of dq
(0.9833) or every lagged change (0.9833) costs little against the shipped set's 0.9838, and
the torque inputs still cost F1 (all inputs 0.9789), so at 1 kHz what the network adds rests
less on the lagged changes than at 500 Hz. On held-out seeds 5000-5002 at 1 kHz (flat and mixed
terrain, zero and random actions; ``results/estimators/hybrid/1000hz``) the pooled F1 is
0.9817 (momentum-observer 0.9760, ann-ukf 0.9586), free swing flagged 0.07 % (0.08 %,
0.57 %); per cell the hybrid is best on both zero-action cells and 0.002 below the
observer on both random-action cells. Regenerate with ``python -m
estimator_lab.hybrid_ablation train --control-hz 1000`` then ``... evaluate --control-hz
1000 --out results/estimators/hybrid/1000hz``.

Everything else (force mapping, missing samples held, finite outputs) is the observer's.
The shipped models are ``models/momentum_hybrid.<rate>hz.npz`` at 500 and 1000 Hz (another
rate raises ``FileNotFoundError``); ``correction=<file>`` loads another.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimator.body import BodyFeatureStream
from estimator.builtin import held
from estimator.impact import foot_force, foot_force_std
from estimator.momentum import LegInertia, MomentumObserver, MomentumResult
from estimator.pipeline import _models_dir
from estimator.protocol import ContactEstimate, RobotDescription, SensorBlock

HYBRID_PREFIX = "momentum_hybrid."
LAGS = (1, 2, 4)  # ticks at 500 Hz (2, 4, 8 ms): the changes of dq and torque the net sees
DEFAULT_INERTIA = LegInertia()
N_INPUTS = 2 + 2 + 2 + 4 + 2 * 2 * len(LAGS) + 4  # q, dq, tau, body, lagged changes, leg


def hybrid_path(control_hz: float) -> Path:
    """The shipped correction at ``control_hz`` (``FileNotFoundError`` if there is none)."""
    path = _models_dir() / f"{HYBRID_PREFIX}{control_hz:g}hz.npz"
    if not path.exists():
        raise FileNotFoundError(f"no shipped momentum-hybrid correction at {control_hz:g} Hz "
                                f"({path.name}; python -m estimator_lab.hybrid_ablation train "
                                f"--control-hz {control_hz:g} writes one)")
    return path


@dataclass(frozen=True)
class Correction:
    """The network: inputs standardized by (mean, scale), tanh hidden layers, a linear output
    (hip, knee) N*m, clipped to +-clip. ``threshold`` is the hybrid's dead band, ``gain``
    the observer's K it was trained for; ``meta`` the training record."""

    mean: np.ndarray
    scale: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    clip: np.ndarray
    threshold: np.ndarray
    gain: float
    hip_alpha: bool = True
    meta: dict | None = None
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # held at 0
    lags: tuple[int, ...] = LAGS  # ticks of the lagged changes (a file without them: LAGS)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(..., N_INPUTS) -> (..., 2) N*m."""
        if self.dropped.size:
            x = np.array(x, dtype=float)
            x[..., self.dropped] = 0.0
        return np.clip(mlp_forward(self.weights, self.biases, (x - self.mean) / self.scale),
                       -self.clip, self.clip)

    def save(self, path: str | Path) -> None:
        arrays = {"mean": self.mean, "scale": self.scale, "clip": self.clip,
                  "threshold": self.threshold, "gain": np.array(self.gain),
                  "hip_alpha": np.array(self.hip_alpha),
                  "dropped": np.asarray(self.dropped, dtype=np.int64),
                  "lags": np.asarray(self.lags, dtype=np.int64),
                  "meta": np.array(json.dumps(self.meta or {}))}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w.astype(np.float32), b.astype(np.float32)
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Correction:
        with np.load(path, allow_pickle=False) as data:
            n = sum(1 for key in data.files if key.startswith("w"))
            out = cls(data["mean"], data["scale"],
                      tuple(data[f"w{i}"].astype(float) for i in range(n)),
                      tuple(data[f"b{i}"].astype(float) for i in range(n)),
                      data["clip"], data["threshold"], float(data["gain"]),
                      bool(data["hip_alpha"]), json.loads(str(data["meta"])),
                      data["dropped"].astype(int) if "dropped" in data.files
                      else np.zeros(0, int),
                      tuple(int(v) for v in data["lags"]) if "lags" in data.files else LAGS)
        if len(out.lags) != len(LAGS) or min(out.lags) < 1:
            raise ValueError(f"{path}: {len(LAGS)} positive lags expected, got {out.lags}")
        if out.mean.shape != (N_INPUTS,) or out.weights[0].shape[0] != N_INPUTS or \
                out.weights[-1].shape[1] != 2:
            raise ValueError(f"{path}: a correction of {N_INPUTS} inputs and 2 outputs "
                             f"expected, got {out.weights[0].shape[0]} -> "
                             f"{out.weights[-1].shape[1]}")
        return out


def mlp_forward(weights, biases, x: np.ndarray) -> np.ndarray:
    h = x
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = h @ w + b
        if i < len(weights) - 1:
            h = np.tanh(h)
    return h


class CorrectionInputs:
    """``correction_inputs`` over consecutive blocks of one stream: holds missing readings
    (as the observer does) and keeps the last ``max(lags)`` ticks of dq and torque."""

    def __init__(self, robot: RobotDescription, dt: float, torque_per_amp: float,
                 lags: tuple[int, ...] = LAGS) -> None:
        self.lags = tuple(int(v) for v in lags)
        self.body = BodyFeatureStream(robot.hip_offsets, dt)
        self.tpa = float(torque_per_amp)
        self.last: dict[str, np.ndarray] | None = None
        self.history = np.zeros((max(self.lags), 4, 4))  # dq (2), tau (2), oldest first

    def __call__(self, block: SensorBlock) -> tuple[np.ndarray, np.ndarray]:
        """(inputs (T, 4, N_INPUTS), held q (T, 4, 2)) of the block."""
        first = self.last is None
        last = self.last or {"q": np.zeros((4, 2)), "dq": np.zeros((4, 2)),
                             "current": np.zeros((4, 2)), "gyro": np.zeros(3),
                             "accel": np.array([0.0, 0.0, 9.81])}
        x = {name: held(getattr(block, name), last[name]) for name in last}
        # a reading never seen yet (NaN from the start) counts as the resting value
        x = {name: np.where(np.isfinite(v), v, last[name]) for name, v in x.items()}
        self.last = {name: v[-1].copy() for name, v in x.items()}
        body = self.body(x["gyro"], x["accel"])
        now = np.concatenate([x["dq"], self.tpa * x["current"]], axis=-1)  # (T, 4, 4)
        if first:
            self.history[:] = now[0]
        series = np.concatenate([self.history, now])  # (H + T, 4, 4)
        h, n = self.history.shape[0], now.shape[0]
        lagged = [now - series[h - lag:h - lag + n] for lag in self.lags]
        self.history = series[-h:].copy()
        legs = np.broadcast_to(np.eye(4), (n, 4, 4))
        inputs = np.concatenate([x["q"], now, body, *lagged, legs], axis=-1)
        return inputs, x["q"]


class MomentumHybrid(MomentumObserver):
    """``momentum-hybrid``: ``MomentumObserver`` with its residual corrected by the network
    of ``correction`` (None: the shipped one of the rate) and the dead band recalibrated for
    it (module docstring). ``threshold`` overrides the file's dead band. ``detail`` is a
    ``MomentumResult`` of the corrected residual; ``detail_raw`` (attribute) the last block's
    raw residual."""

    name = "momentum-hybrid"

    def __init__(self, *, control_hz: float, correction: str | Path | None = None,
                 threshold: tuple[float, float] | np.ndarray | None = None,
                 inertia: LegInertia = DEFAULT_INERTIA, with_std: bool = False) -> None:
        self.correction = Correction.load(hybrid_path(control_hz) if correction is None
                                          else correction)
        dead_band = self.correction.threshold if threshold is None else threshold
        super().__init__(control_hz=control_hz, gain=self.correction.gain,
                         threshold=dead_band, hip_alpha=self.correction.hip_alpha,
                         inertia=inertia, with_std=with_std)
        self._inputs: CorrectionInputs | None = None
        self.detail_raw: np.ndarray | None = None

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        super().reset(first, robot)
        self._inputs = CorrectionInputs(robot, self.dt, self.inertia.torque_per_amp,
                                        self.correction.lags)
        self._inputs(first)

    def corrected(self, block: SensorBlock) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(raw r, corrected r, held q) over the block, each (T, 4, ...)."""
        raw = self._run(block)[0]
        inputs, q = self._inputs(block)
        fix = self.correction(inputs)
        out = raw - fix
        return raw, np.where(np.isfinite(out), out, 0.0), q

    def run(self, block: SensorBlock) -> ContactEstimate:
        raw, r, q = self.corrected(block)
        self.detail_raw = raw
        gap = np.abs(r) - self.threshold
        excess = np.where(gap > 0.0, -np.sign(r) * gap, 0.0)  # the motors' surplus: -r
        force = foot_force(q, excess, self.geometry)
        force = np.where(np.isfinite(force), force, 0.0)
        std = None
        if self.has_std:  # the detection floor, as the observer's (with this dead band)
            std = foot_force_std(q, np.diag(np.square(self.threshold)), self.geometry)
        return ContactEstimate(force, np.hypot(force[..., 0], force[..., 1]),
                               np.any(gap > 0.0, axis=-1),
                               std, MomentumResult(r, self.threshold.copy()))


def describe(path: str | Path) -> dict[str, Any]:
    """A correction file's training record."""
    return Correction.load(path).meta or {}
