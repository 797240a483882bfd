"""``ImpactEstimator``: ANN + UKF + impact mapping, the one object users hold.

    est = ImpactEstimator.from_pretrained(preset="calibrated", batch_shape=(4,))
    est.reset(q, dq)                       # at a swing's start point (or once, continuous)
    result = est.step(q, dq, current, body)  # every control tick

Shapes: ``batch_shape + (2,)`` for per-leg (hip, knee) inputs, e.g. (4, 2) for one robot or
(n_envs, 4, 2) for vectorised environments; ``body`` (the IMU's per-leg features,
``estimator.body.leg_body_features``) is ``batch_shape + (4,)`` and needed only by a model
with the ``body`` inputs (the default). Units: q rad, dq rad/s, current A (or torque N*m
with ``measurement="torque"``), forces N, torques N*m.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from estimator import kernels
from estimator.ann import TorqueModel, load_model, pretrained_path
from estimator.body import BODY_FEATURES, REST_FEATURES
from estimator.kernels import MlpWeights, mlp_weights
from estimator.kinematics import LegGeometry
from estimator.tick import (
    BAD_ANGLE,
    BAD_VELOCITY,
    TickOutputs,
    empty_outputs,
    new_leg_states,
    start_legs,
    tick_params,
)
from estimator.ukf import FilterParams, paper_params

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
        threshold: the tick's T_thr (state-dependent with a calibration that has threshold
            slopes, else the fixed one), (..., 2) N*m.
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
    threshold: np.ndarray

    @classmethod
    def concatenate(cls, results: list[ImpactResult]) -> ImpactResult:
        """One result over the ticks of consecutive ``run`` results (leading axis = tick)."""
        if len(results) == 1:
            return results[0]
        return cls(**{f.name: np.concatenate([getattr(r, f.name) for r in results])
                      for f in fields(cls)})


class CalibrationRateWarning(UserWarning):
    """The shipped calibrations hold none at the estimator's rate; the nearest one is used."""


def _models_dir() -> Path:
    return Path(str(resources.files("estimator") / "models"))


def shipped_rates(prefix: str, folder: Path | None = None) -> list[float]:
    """The control rates (Hz) of the files ``<prefix><rate>hz.json`` in ``folder`` (default:
    the shipped models'), ascending: a per-tick calibration is shipped once per rate."""
    folder = _models_dir() if folder is None else Path(folder)
    rates = []
    for path in folder.glob(f"{prefix}*hz.json"):
        try:
            rates.append(float(path.name[len(prefix):-len("hz.json")]))
        except ValueError:
            continue
    return sorted(rates)


def nearest_shipped(prefix: str, control_hz: float, what: str, remedy: str,
                    folder: Path | None = None, exact: bool = False) -> Path:
    """The file ``<prefix><rate>hz.json`` of ``folder`` (default: the shipped models') at
    ``control_hz``; at a rate without one, the nearest rate's, with a
    ``CalibrationRateWarning`` naming ``what`` and ``remedy`` (``exact``: a
    ``FileNotFoundError`` instead). ``FileNotFoundError`` where there is none at all."""
    folder = _models_dir() if folder is None else Path(folder)
    rates = shipped_rates(prefix, folder)
    if not rates:
        raise FileNotFoundError(f"no shipped {what} in {folder}; {remedy}")
    nearest = min(rates, key=lambda rate: abs(rate - control_hz))
    if abs(nearest - control_hz) > 1e-6 * control_hz:
        message = (f"{what} is shipped at {[f'{r:g} Hz' for r in rates]}, none at "
                   f"{control_hz:g} Hz")
        if exact:
            raise FileNotFoundError(f"{message}; {remedy}")
        warnings.warn(f"{message}; using {nearest:g} Hz's ({remedy})", CalibrationRateWarning,
                      stacklevel=3)
    return folder / f"{prefix}{nearest:g}hz.json"


def shipped_calibration_rates(model_name: str) -> list[float]:
    """The control rates (Hz) the shipped ``model_name`` has a calibration at, ascending:
    the files ``<model>.calibration.<rate>hz.json`` (``quadimpact-calibrate`` wrote each
    from no-load data collected at that rate)."""
    return shipped_rates(f"{model_name}.calibration.")


def calibration_path(model_name: str, control_hz: float = 1000.0) -> Path:
    """The shipped calibration of ``model_name`` at ``control_hz`` (Hz): the filter's noise
    levels and thresholds are per tick, so each rate has its own file. At a rate without
    one, the nearest shipped rate's file, with a ``CalibrationRateWarning`` (calibrate at
    your rate with ``quadimpact-calibrate`` on no-load data of that rate, and pass the file:
    ``load_calibration``, or the envs' ``estimator_calibration``). ``FileNotFoundError``
    for a model without any shipped calibration."""
    return nearest_shipped(
        f"{model_name}.calibration.", control_hz, f"calibration of model {model_name!r}",
        f"run quadimpact-calibrate on no-load data at {control_hz:g} Hz for a calibration of "
        f"your rate; shipped models: body, extended, paper")


THRESHOLD_RULES = ("state", "fixed")


def load_calibration(path: Path, rule: str = "state") -> FilterParams:
    """Filter parameters from a calibration file written by ``estimator.calibrate``.

    ``rule``: ``state``, the file's threshold as calibrated (state-dependent where it was
    calibrated with ``--state-threshold``); ``fixed``, the fixed T_thr of the same rule and
    quantile that such a file also records (a file without one has only a fixed T_thr).
    """
    if rule not in THRESHOLD_RULES:
        raise ValueError(f"rule must be one of {THRESHOLD_RULES}, got {rule!r}")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no calibration at {path}; write one with `quadimpact-calibrate DATASET`"
        )
    data = json.loads(path.read_text())
    try:
        params = data["filter"]
        threshold, slopes = tuple(params["threshold"]), params.get("threshold_slopes")
        if rule == "fixed" and slopes is not None:
            threshold = tuple(data["summary"]["state_threshold"]["fixed_threshold"])
            slopes = None
        return FilterParams(
            sigma_process=tuple(params["sigma_process"]),
            sigma_measurement=tuple(params["sigma_measurement"]),
            threshold=threshold,
            alpha=params.get("alpha", 10.0),
            beta=params.get("beta", 2.0),
            kappa=params.get("kappa", 0.0),
            threshold_slopes=slopes,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: not a valid calibration file ({err})") from None


def raw_residual_threshold(path: Path) -> np.ndarray:
    """The raw-residual baseline's threshold (2,) N*m from a calibration file: its own rule
    (the max or the quantile of |T_m - T_p| over no-load samples, times the margin), or,
    for files written before it was recorded, the margin times the max."""
    summary = json.loads(Path(path).read_text())["summary"]
    if "raw_residual_threshold" in summary:
        return np.asarray(summary["raw_residual_threshold"], dtype=float)
    return summary["margin"] * np.asarray(summary["raw_residual_max"], dtype=float)


class ImpactEstimator:
    """Sensor-free foot impact estimator for 2-DoF legs (Huynh & Bae), batched.

    Checks inputs, picks the backend and builds the ``ImpactResult``; the tick itself (filter,
    impact mapping, swing lifecycle) is ``estimator.tick``, run by ``estimator.kernels``.

    Args:
        model: the no-load torque model T_p = ANN(p_r) (``paper``: 4 inputs; ``extended``:
            adds the joint acceleration, computed here as (dq[k] - dq[k-n]) / (n dt) over
            the model's window in time (``accel_window_ticks``); ``body``: adds the IMU's per-leg
            features too, passed to ``reset``/``step``/``run``).
        params: filter noise levels and threshold (``paper_params()`` or a calibration).
        batch_shape: leading shape of every input, e.g. (4,) legs or (n_envs, 4).
        mode: ``"continuous"`` keeps filtering through stance; ``"swing"`` is the paper's
            lifecycle: ``reset`` at a swing's start point, the filter stops (and the
            detection latches) at the first collision until the next ``reset``.
        dt: control period, s (for the joint acceleration; a model trained at another rate
            keeps its window's span in time).
        measurement: ``"current"`` (A, converted with the model's torque per amp) or
            ``"torque"`` (N*m).
        geometry: link lengths for the force mapping (default: the model's metadata).
        backend: where T_p is computed; the rest of the tick is the same compiled code.
            ``numba``: the MLP runs inside the compiled loop over legs (fast for few legs);
            ``numpy``: the torque model's own ``predict_torque`` on the whole batch (BLAS;
            the only choice for other torque models, e.g. inverse dynamics). ``auto``: numba
            for an MLP ``TorqueModel`` with equal hidden widths and at most
            ``FUSED_MAX_LEGS`` legs, numpy otherwise. The chosen one is ``self.backend``.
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
        if backend not in ("auto", "numpy", "numba"):
            raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
        self.model = model
        self.params = params
        self.batch_shape = tuple(batch_shape)
        self.mode = mode
        self.dt = dt
        self.measurement = measurement
        names = tuple(model.metadata.get("input_names", ()))
        self.uses_acceleration = "ddq_hip" in names or model.n_inputs == 6
        self.n_body = sum(name in BODY_FEATURES for name in names)
        # Ticks the model's acceleration input is differenced over (its data's; 1 before
        # models recorded it).
        self.accel_window = accel_window_ticks(model.metadata, dt)
        if not 1 <= self.accel_window <= 4:
            raise ValueError(f"the model's acceleration window is {self.accel_window} ticks "
                             f"at dt = {dt:g} s; the estimator supports 1..4")
        if model.n_inputs != (6 if self.uses_acceleration else 4) + self.n_body:
            raise ValueError(f"the torque model's inputs {names} are not (q, dq[, ddq][, body "
                             f"features {BODY_FEATURES}])")
        rest = dict(zip(BODY_FEATURES, REST_FEATURES, strict=True))
        self._threshold_origin = np.array([rest.get(name, 0.0) for name in names[2:]]) \
            if names else np.zeros(model.n_inputs - 2)
        slopes = params.threshold_slopes
        if slopes is None:
            self._threshold_slopes = np.zeros((2, model.n_inputs - 2))
        else:
            self._threshold_slopes = np.ascontiguousarray(slopes, dtype=float)
            if self._threshold_slopes.shape != (2, model.n_inputs - 2):
                raise ValueError(f"threshold_slopes must be 2 rows of {model.n_inputs - 2} "
                                 f"(one per model input after the angles), got "
                                 f"{self._threshold_slopes.shape}")
        geom = model.metadata.get("geometry")
        self.geometry = geometry or (LegGeometry(**geom) if geom else LegGeometry())
        self._shape = self.batch_shape + (2,)
        self._n_legs = int(np.prod(self.batch_shape, dtype=int))
        self._no_body = np.zeros((self._n_legs, 0))
        self._tick_params = tick_params(
            dt=dt,
            measurement_scale=model.torque_per_amp if measurement == "current" else 1.0,
            link1=self.geometry.link1,
            link2=self.geometry.link2,
            min_abs_det=MIN_ABS_DET,
            max_abs_angle=MAX_ABS_ANGLE,
            max_abs_velocity=MAX_ABS_VELOCITY,
            process_var=np.square(params.sigma_process),
            measurement_var=np.square(params.sigma_measurement),
            threshold=params.threshold,
            uses_acceleration=self.uses_acceleration,
            accel_window=self.accel_window,
            swing_mode=mode == "swing",
        )
        self._legs = new_leg_states(self._n_legs)
        self._started = False
        self._weights = self._fused_weights(backend)
        self.backend: Literal["numpy", "numba"] = "numpy" if self._weights is None else "numba"

    @classmethod
    def from_pretrained(
        cls,
        preset: Literal["calibrated", "paper"] = "calibrated",
        model: str = "body",
        threshold: Literal["auto", "state", "fixed"] = "auto",
        **kwargs,
    ) -> ImpactEstimator:
        """The shipped ``model`` (``body``, ``extended`` or ``paper``) with the ``preset``
        filter.

        ``paper``: Table I of the paper in SI; ``calibrated``: noise levels and threshold
        estimated from this simulator's no-load data for that model, at the estimator's
        rate 1/``dt`` (``calibration_path``: shipped at 500 Hz and 1 kHz). ``threshold`` (for
        ``calibrated``; ``load_calibration``'s rule): ``auto`` is the state-dependent rule in
        continuous mode and the fixed one in swing mode. The state-dependent rule is a
        per-tick quantile of walking free-swing ticks, which exclude the ticks around
        liftoff; the swing lifecycle starts the filter at liftoff, where the acceleration
        input's lag makes the largest gap of a swing and trips it on most trot-speed swings.
        """
        torque_model = load_model(pretrained_path(model))
        if preset == "paper":
            params = paper_params()
        elif preset == "calibrated":
            if threshold == "auto":
                threshold = "fixed" if kwargs.get("mode") == "swing" else "state"
            params = load_calibration(calibration_path(model, 1.0 / kwargs.get("dt", 1e-3)),
                                      rule=threshold)
        else:
            raise ValueError(f"preset must be 'calibrated' or 'paper', got {preset!r}")
        return cls(torque_model, params, **kwargs)

    def reset(
        self, q: np.ndarray, dq: np.ndarray, mask: np.ndarray | None = None,
        body: np.ndarray | None = None,
    ) -> None:
        """Start (or restart, where ``mask`` (batch_shape) is True) the filters at (q, dq).

        T_f = ANN(p_r at the start point) and C_p = N_p, as in the paper. ``body``
        (batch_shape + (4,)): the IMU features there, for a ``body`` model (default: a body
        at rest).
        """
        q, dq = self._legs_view("q", q), self._legs_view("dq", dq)
        self._raise_for_units(kernels.block_unit_status(q[None], dq[None], self._tick_params))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise ValueError("reset needs finite q and dq (the swing's start state)")
        restart = np.ones(self.batch_shape, bool) if mask is None else np.asarray(mask, bool)
        if restart.shape != self.batch_shape:
            raise ValueError(f"mask must have the batch shape {self.batch_shape}, got "
                             f"{restart.shape}")
        restart = restart.reshape(self._n_legs)
        inputs = [q, dq, np.zeros_like(dq)] if self.uses_acceleration else [q, dq]
        if self.n_body:
            inputs.append(np.broadcast_to(REST_FEATURES, (self._n_legs, self.n_body))
                          if body is None else self._body_view(body, ticks=None))
        start = np.concatenate(inputs, axis=-1).reshape(self.batch_shape + (-1,))
        predicted = self.model.predict_torque(start).reshape(self._n_legs, 2)
        start_legs(self._legs, self._tick_params, restart, predicted, q, dq)
        self._started = True

    def step(self, q: np.ndarray, dq: np.ndarray, measured: np.ndarray,
             body: np.ndarray | None = None) -> ImpactResult:
        """Advance one control tick with encoder state and the driver's reading.

        ``q`` rad, ``dq`` rad/s, ``measured`` A (or N*m), each ``batch_shape + (2,)``;
        ``body`` ``batch_shape + (4,)`` the IMU's per-leg features (a ``body`` model only).

        Missing data (documented in ``estimator.tick.advance_leg``): a joint whose reading is
        NaN/inf runs the filter's prediction only (``measured_torque`` NaN there,
        ``measurement_used`` False for the leg); the other joint still fuses its reading. A
        leg whose q or dq (or body feature) has a NaN/inf holds its last good state, T_p and
        T_thr, and fuses nothing. No NaN reaches the other outputs.
        """
        if not self._started:
            raise RuntimeError("call reset(q, dq) with the start state before step()")
        q, dq = self._legs_view("q", q), self._legs_view("dq", dq)
        measured = self._legs_view("measured", measured)
        body = self._body_view(body, ticks=None)
        if self._weights is None:
            return self._result(self._step_with_torque_model(q, dq, body, measured),
                                self.batch_shape)
        out = empty_outputs((self._n_legs,))
        self._raise_for_units(kernels.fused_step(
            q, dq, body, measured, *self._weights, self._threshold_slopes,
            self._threshold_origin, self._tick_params, self._legs, *out))
        return self._result(out, self.batch_shape)

    def run(self, q: np.ndarray, dq: np.ndarray, measured: np.ndarray,
            body: np.ndarray | None = None) -> ImpactResult:
        """``step`` over a block of ticks: inputs (T,) + batch_shape + (2,) (``body``
        (T,) + batch_shape + (4,)), outputs with the same leading tick axis. One compiled
        call on the numba backend. The whole block's units are checked first: an error
        leaves the estimator unchanged."""
        shape = (np.shape(q)[0],) + self._shape if np.ndim(q) == len(self._shape) + 1 else None
        for name, value in (("q", q), ("dq", dq), ("measured", measured)):
            if shape is None or np.shape(value) != shape:
                raise ValueError(f"{name} must have shape (ticks,) + {self._shape}, got "
                                 f"{np.shape(value)}")
        if not self._started:
            raise RuntimeError("call reset(q, dq) with the start state before run()")
        n_ticks = shape[0]
        q, dq, measured = (np.ascontiguousarray(value, dtype=float).reshape(n_ticks, -1, 2)
                           for value in (q, dq, measured))
        body = self._body_view(body, ticks=n_ticks)
        lead = (n_ticks,) + self.batch_shape
        if self._weights is not None:
            out = empty_outputs((n_ticks, self._n_legs))
            self._raise_for_units(kernels.fused_run(
                q, dq, body, measured, *self._weights, self._threshold_slopes,
                self._threshold_origin, self._tick_params, self._legs, *out))
            return self._result(out, lead)
        self._raise_for_units(kernels.block_unit_status(q, dq, self._tick_params))
        ticks = [self._step_with_torque_model(*tick) for tick in zip(q, dq, body, measured,
                                                                     strict=True)]
        return self._result(TickOutputs(*(np.stack(field) for field in zip(*ticks,
                                                                            strict=True))),
                            lead)

    def _step_with_torque_model(self, q, dq, body, measured) -> TickOutputs:
        """The numpy backend's tick: T_p from ``model.predict_torque`` on the whole batch."""
        status, inputs, ok = kernels.torque_model_inputs(q, dq, body, self.model.n_inputs,
                                                         self._tick_params, self._legs)
        self._raise_for_units(status)
        predicted = self.model.predict_torque(inputs.reshape(self.batch_shape + (-1,)))
        predicted = np.ascontiguousarray(predicted, dtype=float).reshape(self._n_legs, 2)
        out = empty_outputs((self._n_legs,))
        kernels.advance_legs(q, dq, measured, predicted, inputs, ok, self._threshold_slopes,
                             self._threshold_origin, self._tick_params, self._legs, *out)
        return out

    def _body_view(self, body: np.ndarray | None, ticks: int | None) -> np.ndarray:
        """The IMU features as (n_legs, n_body) (or (ticks, n_legs, n_body)), n_body = 0
        for a model without them."""
        lead = () if ticks is None else (ticks,)
        if not self.n_body:
            if body is not None:
                raise ValueError("this torque model takes no body features; pass body=None")
            return self._no_body if ticks is None else np.zeros((ticks, self._n_legs, 0))
        expected = lead + self.batch_shape + (self.n_body,)
        if body is None or np.shape(body) != expected:
            raise ValueError(
                f"this torque model needs the IMU's per-leg features {BODY_FEATURES} "
                f"(estimator.body.leg_body_features): body must have shape {expected}, got "
                f"{None if body is None else np.shape(body)}")
        return np.ascontiguousarray(body, dtype=float).reshape(lead + (self._n_legs,
                                                                       self.n_body))

    def _legs_view(self, name: str, value: np.ndarray) -> np.ndarray:
        """``value`` checked for the shape batch_shape + (2,), as a (n_legs, 2) float array."""
        arr = np.asarray(value, dtype=float)
        if arr.shape != self._shape:
            raise ValueError(
                f"{name} must have shape {self._shape} = batch {self.batch_shape} x (hip, knee)"
                f", got {arr.shape}"
            )
        return np.ascontiguousarray(arr).reshape(self._n_legs, 2)

    @staticmethod
    def _result(out: TickOutputs, lead: tuple[int, ...]) -> ImpactResult:
        """``ImpactResult`` from kernel outputs, (n_legs, ...) -> lead + (...)."""
        if out.force.shape[:-1] == lead:  # already the batch shape: no reshape
            return ImpactResult(*out)
        return ImpactResult(*(a.reshape(lead + a.shape[a.ndim - _CORE_NDIM[k]:])
                              for k, a in enumerate(out)))

    @staticmethod
    def _raise_for_units(status: int) -> None:
        if status == BAD_ANGLE:
            raise _unit_error("q", MAX_ABS_ANGLE, "rad")
        if status == BAD_VELOCITY:
            raise _unit_error("dq", MAX_ABS_VELOCITY, "rad/s")

    def _fused_weights(self, backend: str) -> MlpWeights | None:
        """The MLP for ``kernels.fused_step``, or None where T_p comes from numpy."""
        layers = getattr(self.model, "_layers", None)
        fusable = bool(layers) and len({w.shape[1] for w, _ in layers[:-1]}) == 1
        if backend == "numpy" or (backend == "auto" and not (
                fusable and self._n_legs <= FUSED_MAX_LEGS)):
            return None
        if not fusable:
            raise ValueError("the numba backend needs an MLP TorqueModel with equal hidden widths")
        return mlp_weights(layers, self.model.torque_per_amp)


def accel_window_ticks(metadata: dict, dt: float) -> int:
    """Ticks at period ``dt`` s of the model's joint-acceleration window: the same time span
    as the model's ``accel_window`` ticks at the rate of its training data
    (``dataset.control_rate_hz``, 1 kHz if absent): 4 ticks at 1 kHz are 2 at 500 Hz."""
    ticks = int(metadata.get("accel_window", 1))
    rate = float((metadata.get("dataset") or {}).get("control_rate_hz") or 1000.0)
    return max(1, int(round(ticks / rate / dt)))


# Trailing (per-leg) dimensions of each ImpactResult field, in field order.
_CORE_NDIM = (1, 0, 1, 0, 1, 1, 1, 2, 0, 0, 1)


def _unit_error(name: str, limit: float, unit: str) -> ValueError:
    return ValueError(
        f"{name} has values beyond {limit:g} {unit}: expected {unit} (degrees, rpm or "
        "motor-side units must be converted first)"
    )

