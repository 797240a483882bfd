"""``ImpactEstimator``: ANN + UKF + impact mapping, the one object users hold.

    est = ImpactEstimator.from_pretrained(preset="calibrated", batch_shape=(4,))
    est.reset(q, dq)                       # at a swing's start point (or once, continuous)
    result = est.step(q, dq, current)      # every control tick

Shapes: ``batch_shape + (2,)`` for per-leg (hip, knee) inputs, e.g. (4, 2) for one robot or
(n_envs, 4, 2) for vectorised environments. Units: q rad, dq rad/s, current A (or torque
N*m with ``measurement="torque"``), forces N, torques N*m.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from estimator.ann import TorqueModel, load_model, pretrained_path
from estimator.impact import collision_detected, foot_force, lever_arm_force, torque_excess
from estimator.kinematics import LegGeometry
from estimator.ukf import FilterParams, KalmanTorqueFilter, paper_params

Mode = Literal["continuous", "swing"]
MAX_ABS_ANGLE = 2 * np.pi  # rad: larger values are degrees or unwrapped encoder counts
MAX_ABS_VELOCITY = 200.0  # rad/s at the joint: larger values are rpm or motor-side speed
# Below this many legs the compiled kernel wins (numpy pays ~1 us per array operation);
# above it numpy's vectorised tanh and BLAS win (measured: benchmarks/bench_estimator.py).
FUSED_MAX_LEGS = 32
MIN_ABS_DET = 1e-3  # m^2: below it the leg is too straight for a foot force (see impact.py)


@dataclass(frozen=True)
class ImpactResult:
    """One tick's estimate; leading shape ``batch_shape`` everywhere.

    Attributes:
        force: foot contact force in the leg plane (x forward, z up), (..., 2) N, from
            F = -J(q)^-T dT with the dead-banded torque gap dT.
        force_magnitude: |force|, (...) N.
        intensity: the paper's eq. 10 lever-arm F = (T_H / link1, T_K / link2), (..., 2) N.
        detected: collision flag, (...) bool (any intensity element > 0; latched in swing
            mode).
        predicted_torque: T_p = ANN(p_r), (..., 2) N*m.
        filtered_torque: T_f, (..., 2) N*m.
        measured_torque: T_m, (..., 2) N*m (NaN where the sample was missing).
        covariance: C_p, (..., 2, 2) (N*m)^2.
        measurement_used: (...) bool, False where a joint's sample was missing or
            non-finite (that joint ran the prediction only; the other still updates).
        active: (...) bool, False where the swing-mode filter has stopped.
    """

    force: np.ndarray
    force_magnitude: np.ndarray
    intensity: np.ndarray
    detected: np.ndarray
    predicted_torque: np.ndarray
    filtered_torque: np.ndarray
    measured_torque: np.ndarray
    covariance: np.ndarray
    measurement_used: np.ndarray
    active: np.ndarray


def calibration_path(model_name: str) -> Path:
    return Path(str(resources.files("estimator") / "models" / f"{model_name}.calibration.json"))


def load_calibration(path: Path) -> FilterParams:
    """Filter parameters from a calibration file written by ``estimator.calibrate``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no calibration at {path}; write one with `python -m estimator.calibrate DATASET`"
        )
    data = json.loads(path.read_text())
    try:
        params = data["filter"]
        return FilterParams(
            sigma_process=tuple(params["sigma_process"]),
            sigma_measurement=tuple(params["sigma_measurement"]),
            threshold=tuple(params["threshold"]),
            alpha=params.get("alpha", 10.0),
            beta=params.get("beta", 2.0),
            kappa=params.get("kappa", 0.0),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: not a valid calibration file ({err})") from None


class ImpactEstimator:
    """Sensor-free foot impact estimator for 2-DoF legs (Huynh & Bae), batched.

    Args:
        model: the no-load torque model T_p = ANN(p_r) (``paper``: 4 inputs; ``extended``:
            adds the joint acceleration, computed here as (dq[k] - dq[k-1]) / dt).
        params: filter noise levels and threshold (``paper_params()`` or a calibration).
        batch_shape: leading shape of every input, e.g. (4,) legs or (n_envs, 4).
        mode: ``"continuous"`` keeps filtering through stance; ``"swing"`` is the paper's
            lifecycle: ``reset`` at a swing's start point, the filter stops (and the
            detection latches) at the first collision until the next ``reset``.
        dt: control period, s (for the joint acceleration).
        measurement: ``"current"`` (A, converted with the model's torque per amp) or
            ``"torque"`` (N*m).
        geometry: link lengths for the force mapping (default: the model's metadata).
        backend: ``numba`` runs the tick as one compiled kernel (``estimator._fused``);
            ``numpy`` is the reference path, and the only one for other torque models (e.g.
            inverse dynamics). ``auto``: numba for an MLP ``TorqueModel`` with equal hidden
            widths and at most ``FUSED_MAX_LEGS`` legs, numpy otherwise.
    """

    def __init__(
        self,
        model: TorqueModel,
        params: FilterParams,
        batch_shape: tuple[int, ...] = (4,),
        mode: Mode = "continuous",
        dt: float = 1e-3,
        measurement: Literal["current", "torque"] = "current",
        geometry: LegGeometry | None = None,
        backend: Literal["auto", "numpy", "numba"] = "auto",
    ) -> None:
        if mode not in ("continuous", "swing"):
            raise ValueError(f"mode must be 'continuous' or 'swing', got {mode!r}")
        if measurement not in ("current", "torque"):
            raise ValueError(f"measurement must be 'current' or 'torque', got {measurement!r}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        self.model = model
        self.params = params
        self.batch_shape = tuple(batch_shape)
        self.mode = mode
        self.dt = dt
        self.measurement = measurement
        self.uses_acceleration = model.n_inputs == 6
        geom = model.metadata.get("geometry")
        self.geometry = geometry or (LegGeometry(**geom) if geom else LegGeometry())
        self._scale = model.torque_per_amp if measurement == "current" else 1.0
        self._threshold = np.asarray(params.threshold, dtype=float)
        self.filter = KalmanTorqueFilter(params, self.batch_shape)
        self._shape = self.batch_shape + (2,)
        self._prev_tp = np.zeros(self._shape)
        self._prev_dq = np.zeros(self._shape)
        self._prev_q = np.zeros(self._shape)
        self._active = np.zeros(self.batch_shape, dtype=bool)
        self._latched = np.zeros(self.batch_shape, dtype=bool)
        self._frozen: ImpactResult | None = None
        self._started = False
        self._kernel = self._make_kernel(backend)

    @classmethod
    def from_pretrained(
        cls,
        preset: Literal["calibrated", "paper"] = "calibrated",
        model: str = "extended",
        **kwargs,
    ) -> ImpactEstimator:
        """The shipped ``model`` (``extended`` or ``paper``) with the ``preset`` filter.

        ``paper``: Table I of the paper in SI; ``calibrated``: noise levels and threshold
        estimated from this simulator's no-load data for that model.
        """
        torque_model = load_model(pretrained_path(model))
        if preset == "paper":
            params = paper_params()
        elif preset == "calibrated":
            params = load_calibration(calibration_path(model))
        else:
            raise ValueError(f"preset must be 'calibrated' or 'paper', got {preset!r}")
        return cls(torque_model, params, **kwargs)

    def _check(self, name: str, value: np.ndarray, limit: float | None, unit: str) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != self._shape:
            raise ValueError(
                f"{name} must have shape {self._shape} = batch {self.batch_shape} x (hip, knee)"
                f", got {arr.shape}"
            )
        if limit is not None and np.any(np.abs(arr[np.isfinite(arr)]) > limit):
            raise _unit_error(name, limit, unit)
        return arr

    def _predict_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        parts = (q, dq, ddq) if self.uses_acceleration else (q, dq)
        return self.model.predict_torque(np.concatenate(parts, axis=-1))

    def reset(
        self, q: np.ndarray, dq: np.ndarray, mask: np.ndarray | None = None
    ) -> None:
        """Start (or restart, where ``mask`` (batch_shape) is True) the filters at (q, dq).

        T_f = ANN(p_r at the start point) and C_p = N_p, as in the paper.
        """
        q = self._check("q", q, MAX_ABS_ANGLE, "rad")
        dq = self._check("dq", dq, MAX_ABS_VELOCITY, "rad/s")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise ValueError("reset needs finite q and dq (the swing's start state)")
        restart = np.ones(self.batch_shape, bool) if mask is None else np.asarray(mask, bool)
        if restart.shape != self.batch_shape:
            raise ValueError(f"mask must have the batch shape {self.batch_shape}, got "
                             f"{restart.shape}")
        if self._kernel is not None and self._started:
            self._unpack()
        tp = self._predict_torque(q, dq, np.zeros(self._shape))
        self.filter.reset(tp, restart)
        where = restart[..., None]
        self._prev_tp = np.where(where, tp, self._prev_tp)
        self._prev_dq = np.where(where, dq, self._prev_dq)
        self._prev_q = np.where(where, q, self._prev_q)
        self._active = self._active | restart
        self._latched = self._latched & ~restart
        self._started = True
        if self._kernel is not None:
            self._pack()

    def step(self, q: np.ndarray, dq: np.ndarray, measured: np.ndarray) -> ImpactResult:
        """Advance one control tick with encoder state and the driver's reading.

        ``q`` rad, ``dq`` rad/s, ``measured`` A (or N*m), each ``batch_shape + (2,)``. A leg
        whose measurement is NaN/inf (or whose q/dq is) runs the prediction only and is
        flagged in ``measurement_used``; no NaN reaches the outputs.
        """
        if not self._started:
            raise RuntimeError("call reset(q, dq) with the start state before step()")
        if self._kernel is not None:
            return self._step_fused(q, dq, measured)
        q = self._check("q", q, MAX_ABS_ANGLE, "rad")
        dq = self._check("dq", dq, MAX_ABS_VELOCITY, "rad/s")
        measured_torque = self._check("measured", measured, None, "") * self._scale
        state_ok = np.all(np.isfinite(q), -1) & np.all(np.isfinite(dq), -1)
        # Per joint: a missing hip current does not discard a good knee reading.
        joint_ok = np.isfinite(measured_torque) & state_ok[..., None]
        sample_ok = np.all(joint_ok, -1)
        if not np.all(state_ok):  # hold the last good state where the encoders dropped out
            q = np.where(state_ok[..., None], q, self._prev_q)
            dq = np.where(state_ok[..., None], dq, self._prev_dq)
        ddq = (dq - self._prev_dq) / self.dt
        tp = self._predict_torque(q, dq, ddq)
        tp = np.where(state_ok[..., None], tp, self._prev_tp)
        running = self._active & ~self._latched if self.mode == "swing" else self._active
        self.filter.predict(tp - self._prev_tp, running)
        self.filter.update(measured_torque, joint_ok & running[..., None])
        self._prev_tp, self._prev_dq, self._prev_q = tp, dq, q
        # A leg never reset has no filter running: it reports no impact.
        excess = np.where(self._active[..., None],
                          torque_excess(self.filter.x, tp, self._threshold), 0.0)
        intensity = lever_arm_force(np.abs(excess), self.geometry)
        force = foot_force(q, excess, self.geometry, MIN_ABS_DET)
        detected = collision_detected(intensity)
        result = ImpactResult(
            force=force,
            force_magnitude=np.hypot(force[..., 0], force[..., 1]),
            intensity=intensity,
            detected=detected,
            predicted_torque=tp,
            filtered_torque=self.filter.x.copy(),
            measured_torque=np.where(joint_ok, measured_torque, np.nan),
            covariance=self.filter.covariance,
            measurement_used=sample_ok & running,
            active=running,
        )
        if self.mode == "swing":
            result = self._swing_lifecycle(result)
        return result

    def run(self, q: np.ndarray, dq: np.ndarray, measured: np.ndarray) -> ImpactResult:
        """``step`` over a block of ticks: inputs (T,) + batch_shape + (2,), outputs with
        the same leading tick axis. One compiled call on the numba backend."""
        shape = (np.shape(q)[0],) + self._shape if np.ndim(q) == len(self._shape) + 1 else None
        for name, value in (("q", q), ("dq", dq), ("measured", measured)):
            if shape is None or np.shape(value) != shape:
                raise ValueError(f"{name} must have shape (ticks,) + {self._shape}, got "
                                 f"{np.shape(value)}")
        if not self._started:
            raise RuntimeError("call reset(q, dq) with the start state before run()")
        if self._kernel is None:
            steps = [self.step(*tick) for tick in zip(q, dq, measured, strict=True)]
            return ImpactResult(*(np.stack([getattr(r, f.name) for r in steps])
                                  for f in dataclasses.fields(ImpactResult)))
        k, n_ticks = self._kernel, shape[0]
        inputs = [np.ascontiguousarray(value, dtype=float).reshape(n_ticks, k["n"], 2)
                  for value in (q, dq, measured)]
        out = k["module"].fused_run(*inputs, *k["args"], k["state"], k["flags"])
        self._raise_unit_status(out[0])
        lead = (n_ticks,) + self.batch_shape
        return ImpactResult(*(a.reshape(lead + a.shape[2:]) for a in out[1:]))

    def _raise_unit_status(self, status: int) -> None:
        if status == self._kernel["module"].BAD_ANGLE:
            raise _unit_error("q", MAX_ABS_ANGLE, "rad")
        if status == self._kernel["module"].BAD_VELOCITY:
            raise _unit_error("dq", MAX_ABS_VELOCITY, "rad/s")

    def _make_kernel(self, backend: str) -> dict | None:
        """Weights and parameters for ``estimator._fused.fused_step``, or None (numpy path)."""
        if backend not in ("auto", "numpy", "numba"):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
        layers = getattr(self.model, "_layers", None)
        fusable = bool(layers) and len({w.shape[1] for w, _ in layers[:-1]}) == 1
        n = int(np.prod(self.batch_shape, dtype=int))
        if backend == "numpy" or (backend == "auto" and not (fusable and n <= FUSED_MAX_LEGS)):
            return None
        if not fusable:
            raise ValueError("the numba backend needs an MLP TorqueModel with equal hidden widths")
        from estimator import _fused

        width = layers[0][0].shape[1]
        hidden = layers[1:-1]
        params = np.zeros(_fused.N_PARAMS)
        params[[_fused.P_DT, _fused.P_SCALE, _fused.P_LINK1, _fused.P_LINK2, _fused.P_MIN_DET,
                _fused.P_MAX_ANGLE, _fused.P_MAX_VELOCITY]] = (
            self.dt, self._scale, self.geometry.link1, self.geometry.link2, MIN_ABS_DET,
            MAX_ABS_ANGLE, MAX_ABS_VELOCITY)
        params[_fused.P_Q0:_fused.P_Q0 + 2] = np.square(self.params.sigma_process)
        params[_fused.P_R0:_fused.P_R0 + 2] = np.square(self.params.sigma_measurement)
        params[_fused.P_THR0:_fused.P_THR0 + 2] = self._threshold
        params[_fused.P_USE_ACC] = float(self.uses_acceleration)
        params[_fused.P_SWING] = float(self.mode == "swing")
        return {
            "module": _fused,
            # Weights transposed to (fan_out, fan_in); the output layer gives T_p in N*m.
            "args": (
                np.ascontiguousarray(layers[0][0].T), np.ascontiguousarray(layers[0][1]),
                np.ascontiguousarray(np.stack([w.T for w, _ in hidden]) if hidden
                                     else np.zeros((0, width, width))),
                np.ascontiguousarray(np.stack([b for _, b in hidden]) if hidden
                                     else np.zeros((0, width))),
                np.ascontiguousarray(layers[-1][0].T * self.model.torque_per_amp),
                np.ascontiguousarray(layers[-1][1] * self.model.torque_per_amp),
                params,
            ),
            "state": np.zeros((n, _fused.N_STATE_ROWS, 2)),
            "flags": np.zeros((n, 2), dtype=bool),
            "n": n,
        }

    def _state_rows(self) -> dict[int, np.ndarray]:
        f = self._kernel["module"]
        return {f.X: self.filter.x, f.VAR: self.filter.variance, f.PREV_TP: self._prev_tp,
                f.PREV_DQ: self._prev_dq, f.PREV_Q: self._prev_q}

    def _unpack(self) -> None:
        """Kernel state -> the numpy-path attributes (before a reset edits them)."""
        k, n = self._kernel, self._kernel["n"]
        for row, target in self._state_rows().items():
            target.reshape(n, 2)[...] = k["state"][:, row]
        self._active = k["flags"][:, 0].reshape(self.batch_shape).copy()
        self._latched = k["flags"][:, 1].reshape(self.batch_shape).copy()

    def _pack(self) -> None:
        """The numpy-path attributes -> kernel state (after a reset)."""
        k, n = self._kernel, self._kernel["n"]
        for row, source in self._state_rows().items():
            k["state"][:, row] = source.reshape(n, 2)
        k["flags"][:, 0] = self._active.reshape(n)
        k["flags"][:, 1] = self._latched.reshape(n)

    def _step_fused(self, q, dq, measured) -> ImpactResult:
        k = self._kernel
        n, b = k["n"], self.batch_shape
        # Unit limits are checked inside the kernel, in the same pass as the tick.
        inputs = [np.ascontiguousarray(self._check(name, value, None, "")).reshape(n, 2)
                  for name, value in (("q", q), ("dq", dq), ("measured", measured))]
        out = k["module"].fused_step(*inputs, *k["args"], k["state"], k["flags"])
        self._raise_unit_status(out[0])
        if len(b) == 1:  # the kernel's (n, ...) outputs already have the batch shape
            return ImpactResult(*out[1:])
        return ImpactResult(*(a.reshape(b + a.shape[1:]) for a in out[1:]))

    def _swing_lifecycle(self, result: ImpactResult) -> ImpactResult:
        """Stop a leg at its first detection: it reports that tick's estimate until reset."""
        newly = result.detected & ~self._latched
        self._frozen = result if self._frozen is None else _select(newly, result, self._frozen)
        self._latched = self._latched | newly
        out = _select(self._latched, self._frozen, result)
        # A stopped leg uses no measurement (the live result knows: its filter is idle).
        return dataclasses.replace(out, active=self._active & ~self._latched,
                                   measurement_used=result.measurement_used)


def _unit_error(name: str, limit: float, unit: str) -> ValueError:
    return ValueError(
        f"{name} has values beyond {limit:g} {unit}: expected {unit} (degrees, rpm or "
        "motor-side units must be converted first)"
    )


def _select(mask: np.ndarray, a: ImpactResult, b: ImpactResult) -> ImpactResult:
    """Field-wise ``a`` where ``mask`` (batch_shape) is True, else ``b``."""
    fields = {}
    for name, value in vars(a).items():
        m = mask.reshape(mask.shape + (1,) * (np.ndim(value) - mask.ndim))
        fields[name] = np.where(m, value, getattr(b, name))
    return ImpactResult(**fields)
