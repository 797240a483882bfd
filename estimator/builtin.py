"""The built-in contact estimators behind ``estimator.protocol``: the paper's ANN + UKF
(``ann-ukf``, the default), its unfiltered residual (``raw-residual``) and the simulator's
truth (``oracle``, an upper bound). The generalized-momentum observer is
``estimator.momentum``; the fixed-base inverse-dynamics model, which needs the simulator,
``estimator_lab.inverse_dynamics``."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from estimator.ann import load_model, pretrained_path
from estimator.body import BodyFeatureStream
from estimator.impact import foot_force, foot_force_std, lever_arm_force, torque_excess
from estimator.pipeline import (
    ImpactEstimator,
    calibration_path,
    load_calibration,
    raw_residual_threshold,
)
from estimator.protocol import (
    ContactEstimate,
    EstimatorError,
    RobotDescription,
    SensorBlock,
)


class FilteredResidualEstimator:
    """The paper's filter, dead band and force mapping around an ``ImpactEstimator``
    (``impact``), whatever its no-load torque model: reset and run it on the protocol's
    blocks, with the IMU's per-leg features (``estimator.body``) for a model that takes
    them. ``detail`` of each estimate is the ``ImpactResult``.

    Args:
        impact: the estimator, batch shape (4,), at the control period ``impact.dt``.
        with_std: also return ``force_std``, the foot force whose torques equal the tick's
            threshold (costs ~70 us a block).
    """

    name = "filtered-residual"

    def __init__(self, impact: ImpactEstimator, with_std: bool = False) -> None:
        if impact.batch_shape != (4,):
            raise ValueError(f"the estimator runs 4 legs: batch_shape (4,), got "
                             f"{impact.batch_shape}")
        self.impact = impact
        self.dt = impact.dt
        self.has_std = bool(with_std)
        self.geometry = impact.geometry
        self._stream: BodyFeatureStream | None = None
        self._last_q = np.zeros((4, 2))

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        self._last_q = np.asarray(first.q[0], dtype=float)
        body = None
        if self.impact.n_body:
            self._stream = BodyFeatureStream(robot.hip_offsets, self.dt)
            body = self._stream(first.gyro, first.accel)[0]
        self.impact.reset(first.q[0], first.dq[0], body=body)

    def run(self, block: SensorBlock) -> ContactEstimate:
        body = self._stream(block.gyro, block.accel) if self.impact.n_body else None
        result = self.impact.run(block.q, block.dq, block.current, body)
        std = None
        if self.has_std:
            q = held(block.q, self._last_q)
            self._last_q = q[-1]
            floor = result.threshold
            std = foot_force_std(q, floor[..., :, None] * np.eye(2) * floor[..., None, :],
                                 self.geometry)
        return ContactEstimate(result.force, result.force_magnitude, result.detected, std,
                               result)


class AnnUkfEstimator(FilteredResidualEstimator):
    """``ann-ukf``, the paper's method (Huynh & Bae): T_p = ANN(q, dq[, IMU body features]),
    a UKF on the measured torque, F = -J^-T (T_f - T_p, dead-banded), over the 4 legs.

    Args:
        control_hz: control rate, Hz.
        model: the shipped torque model, ``body`` (default: with the IMU's per-leg features,
            ``estimator.body``), ``extended`` or ``paper``.
        preset: ``calibrated`` (this simulator's no-load data at the rate) or ``paper``
            (Table I).
        calibration: a calibration file of ``model`` (``quadimpact-calibrate``) instead of
            the shipped one; ``threshold`` is its rule (``auto``: state-dependent in
            continuous mode, fixed in swing mode; ``state``, ``fixed``).
        mode: ``continuous`` or the paper's ``swing`` lifecycle (``ImpactEstimator``).
        with_std: as ``FilteredResidualEstimator``'s.
    """

    name = "ann-ukf"

    def __init__(
        self,
        *,
        control_hz: float,
        model: str = "body",
        preset: Literal["calibrated", "paper"] = "calibrated",
        calibration: str | Path | None = None,
        threshold: Literal["auto", "state", "fixed"] = "auto",
        mode: Literal["continuous", "swing"] = "continuous",
        with_std: bool = False,
    ) -> None:
        dt = 1.0 / float(control_hz)
        if calibration is None:
            impact = ImpactEstimator.from_pretrained(
                preset=preset, model=model, threshold=threshold, batch_shape=(4,), dt=dt,
                mode=mode)
        else:  # the user's own calibration of the shipped model (e.g. at another rate)
            rule = "fixed" if threshold == "fixed" or (threshold == "auto" and mode == "swing") \
                else "state"
            impact = ImpactEstimator(load_model(pretrained_path(model)),
                                     load_calibration(Path(calibration), rule=rule),
                                     batch_shape=(4,), dt=dt, mode=mode)
        super().__init__(impact, with_std=with_std)
        self.model_name = model


def held(q: np.ndarray, before: np.ndarray) -> np.ndarray:
    """``q`` (T, legs, 2) with each missing (NaN) reading replaced by the last good one
    (``before`` (legs, 2) ahead of the block), as the driver holds it."""
    q = np.asarray(q, dtype=float)
    if np.all(np.isfinite(q)):
        return q
    out, last = q.copy(), np.asarray(before, dtype=float)
    for k in range(out.shape[0]):
        out[k] = last = np.where(np.isfinite(out[k]), out[k], last)
    return out


class RawResidualEstimator:
    """The ANN's raw residual, no filter: a contact where |T_m - T_p| of a joint exceeds the
    calibration's raw-residual threshold (the same quantile and margin of the same no-load
    data as the UKF's T_thr), F = -J^-T (T_m - T_p, dead-banded).

    Args: ``control_hz``, ``model``, ``calibration`` as ``AnnUkfEstimator``'s.
    """

    name = "raw-residual"
    has_std = False

    def __init__(self, *, control_hz: float, model: str = "body",
                 calibration: str | Path | None = None) -> None:
        self._ann = AnnUkfEstimator(control_hz=control_hz, model=model,
                                    calibration=calibration)
        self.dt = self._ann.dt
        path = calibration_path(model, control_hz) if calibration is None else Path(calibration)
        self.threshold = raw_residual_threshold(path)  # (2,) N*m
        self.geometry = self._ann.geometry

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        self._ann.reset(first, robot)

    def run(self, block: SensorBlock) -> ContactEstimate:
        result = self._ann.run(block).detail
        measured = result.measured_torque
        usable = np.isfinite(measured)
        excess = torque_excess(np.where(usable, measured, result.predicted_torque),
                               result.predicted_torque, self.threshold)
        detected = np.any(lever_arm_force(np.abs(excess), self.geometry) > 0, axis=-1)
        force = foot_force(np.nan_to_num(block.q), excess, self.geometry)
        return ContactEstimate(force, np.hypot(force[..., 0], force[..., 1]), detected,
                               None, result)


class OracleEstimator:
    """PyBullet's contact, for upper bounds: the normal force on any link of the leg
    (``truth="leg"``, default) or on the foot (``truth="foot"``), flagged at >= 1 N. Its
    force vector is (0, N): the leg-plane normal only. It needs the simulator's
    ``SensorBlock.truth``; on a real robot's log it raises."""

    name = "oracle"
    has_std = False

    def __init__(self, *, control_hz: float, truth: Literal["leg", "foot"] = "leg",
                 threshold: float = 1.0) -> None:
        if truth not in ("leg", "foot"):
            raise ValueError(f"oracle truth must be 'leg' or 'foot', got {truth!r}")
        self.dt = 1.0 / float(control_hz)
        self.truth, self.threshold = truth, float(threshold)

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        self._require_truth(first)

    def run(self, block: SensorBlock) -> ContactEstimate:
        self._require_truth(block)
        normal = np.asarray(block.truth.leg_normal if self.truth == "leg"
                            else block.truth.foot_normal, dtype=float)
        force = np.zeros(normal.shape + (2,))
        force[..., 1] = normal
        return ContactEstimate(force, normal.copy(), normal >= self.threshold)

    def _require_truth(self, block: SensorBlock) -> None:
        if block.truth is None:
            raise EstimatorError("estimator 'oracle' reads the simulator's contact "
                                 "(SensorBlock.truth), which this block lacks: it runs in "
                                 "the envs, not on a real robot's log")
