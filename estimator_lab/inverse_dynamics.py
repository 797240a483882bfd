"""The model-based baseline: no-load torque from PyBullet's inverse dynamics.

The "complex dynamic model" the paper avoids: T_p = ID(q, dq, ddq) + friction(dq), with the
exact rigid-body model of the hung robot and the motor model's own friction law. It has the
same interface as ``estimator.ann.TorqueModel`` (``predict_torque``, ``n_inputs`` = 6,
``torque_per_amp``), so the same filter and thresholds run on top of it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator.builtin import FilteredResidualEstimator
from estimator.pipeline import ImpactEstimator, load_calibration, nearest_shipped
from quadenv.motor import MotorParams, friction_torque
from quadenv.robot import LEG_NAMES, Quadruped, Scene


class InverseDynamicsModel:
    """T_p from PyBullet's ``calculateInverseDynamics`` on a fixed-base copy of the robot.

    Inputs are (..., 4 legs, 6) = (q, dq, ddq) per leg in rad, rad/s, rad/s^2; the leg axis
    must be the second to last one, since the legs are coupled through one multibody call.
    """

    n_inputs = 6

    def __init__(self, motor: MotorParams | None = None) -> None:
        self.motor = motor if motor is not None else MotorParams()
        self._scene = Scene()
        self._robot = Quadruped(self._scene, np.random.default_rng(0), fixed_base=True,
                                motor=self.motor)
        self.metadata = {"input_set": "extended", "motor": vars(self.motor)}

    @property
    def torque_per_amp(self) -> float:
        return self.motor.torque_per_amp

    def predict_torque(self, inputs: np.ndarray) -> np.ndarray:
        """No-load joint torques (..., 4, 2), N*m."""
        x = np.asarray(inputs, dtype=float)
        if x.shape[-2:] != (len(LEG_NAMES), 6):
            raise ValueError(
                f"inputs must have shape (..., 4, 6) = (legs, q dq ddq); got {x.shape}"
            )
        flat = x.reshape(-1, 4, 6)
        out = np.empty(flat.shape[:-1] + (2,))
        c, body = self._scene.client, self._robot.body_id
        for i, sample in enumerate(flat):
            tau = c.calculateInverseDynamics(
                body,
                sample[:, 0:2].ravel().tolist(),
                sample[:, 2:4].ravel().tolist(),
                sample[:, 4:6].ravel().tolist(),
            )
            out[i] = np.reshape(tau, (4, 2))
        out += friction_torque(flat[..., 2:4], self.motor)
        return out.reshape(x.shape[:-1] + (2,))

    def predict_current(self, inputs: np.ndarray) -> np.ndarray:
        return self.predict_torque(inputs) / self.torque_per_amp

    def close(self) -> None:
        self._scene.close()



CALIBRATIONS = Path(__file__).resolve().parent / "data"


class InverseDynamicsEstimator(FilteredResidualEstimator):
    """``inverse-dynamics``: the model-based baseline behind ``estimator.protocol``, the
    ANN-UKF's filter, fixed threshold and force mapping with T_p from
    ``InverseDynamicsModel`` (the hung robot's exact rigid-body model: the body's motion is
    missing) instead of the ANN. Its joint acceleration is the one-tick difference of dq.

    Args:
        control_hz: Hz; the filter's calibration of that rate (shipped at 500 Hz and 1 kHz
            in ``estimator_lab/data``, from ``quadimpact-report``'s model-based
            calibration), or ``calibration``, a file of that form.
    """

    name = "inverse-dynamics"

    def __init__(self, *, control_hz: float, calibration: str | Path | None = None) -> None:
        if calibration is None:
            calibration = shipped_calibration(control_hz)
        super().__init__(ImpactEstimator(
            InverseDynamicsModel(), load_calibration(Path(calibration), rule="fixed"),
            batch_shape=(4,), backend="numpy", dt=1.0 / float(control_hz)))


def shipped_calibration(control_hz: float) -> Path:
    """The shipped filter calibration of the inverse-dynamics model at ``control_hz``."""
    return nearest_shipped("inverse_dynamics.calibration.", control_hz,
                           "inverse-dynamics calibration", "pass calibration=<a file of "
                           "quadimpact-report's model-based calibration>", CALIBRATIONS,
                           exact=True)
