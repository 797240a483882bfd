"""Sensor-free impact estimation (ANN + UKF), and the contact-estimator protocol any
estimator follows. Never imports the simulator (pybullet, quadenv), so it runs on a real
robot's logs.

    from estimator import make_estimator, SensorBlock, RobotDescription
    est = make_estimator("momentum-hybrid", control_hz=500)  # or "ann-ukf", ...
    est.reset(first_tick, RobotDescription(hip_offsets))
    estimate = est.run(block)                                # ContactEstimate

The names below load their module on first use, so ``import estimator.body`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "ContactEstimate": "estimator.protocol",
    "ContactEstimator": "estimator.protocol",
    "ContactTruth": "estimator.protocol",
    "EstimatorError": "estimator.protocol",
    "EstimatorOptionsError": "estimator.protocol",
    "RobotDescription": "estimator.protocol",
    "SensorBlock": "estimator.protocol",
    "CheckedEstimator": "estimator.registry",
    "DEFAULT_ESTIMATOR": "estimator.registry",
    "MODEL_BASED_ESTIMATOR": "estimator.registry",
    "PAPER_ESTIMATOR": "estimator.registry",
    "default_estimator": "estimator.registry",
    "ENTRY_POINT_GROUP": "estimator.registry",
    "estimator_names": "estimator.registry",
    "make_estimator": "estimator.registry",
    "register_estimator": "estimator.registry",
    "AnnUkfEstimator": "estimator.builtin",
    "OracleEstimator": "estimator.builtin",
    "RawResidualEstimator": "estimator.builtin",
    "MomentumObserver": "estimator.momentum",
    "MomentumHybrid": "estimator.hybrid",
    "ImpactEstimator": "estimator.pipeline",
    "ImpactResult": "estimator.pipeline",
    "calibration_path": "estimator.pipeline",
    "load_calibration": "estimator.pipeline",
    "FilterParams": "estimator.ukf",
    "paper_params": "estimator.ukf",
    "TorqueModel": "estimator.ann",
    "load_model": "estimator.ann",
    "LegGeometry": "estimator.kinematics",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'estimator' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
