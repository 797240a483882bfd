"""The physics-plus-ANN hybrid (estimator.hybrid, ``momentum-hybrid``): the correction
network's shapes, the protocol, the shipped file, and on a held-out recorded episode that
the correction narrows the free-swing residual."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.hybrid import (
    N_INPUTS,
    Correction,
    CorrectionInputs,
    MomentumHybrid,
    hybrid_path,
)
from estimator.protocol import RobotDescription, SensorBlock
from estimator.registry import BUILTIN_ESTIMATORS, estimator_names, make_estimator

HIPS = np.array([[0.22, 0.18, 0.0], [0.22, -0.18, 0.0], [-0.22, 0.18, 0.0],
                 [-0.22, -0.18, 0.0]])
ROBOT = RobotDescription(HIPS)


def walking_block(n: int, start: int = 0, seed: int = 0) -> SensorBlock:
    """A made-up moving robot: swinging legs, a pitching body, noisy readings."""
    rng = np.random.default_rng(seed)
    t = (start + np.arange(n))[:, None, None] * 0.002
    phase = np.arange(4)[None, :, None] * np.pi / 2
    q = np.concatenate([0.6 + 0.3 * np.sin(8 * t + phase),
                        1.2 + 0.4 * np.cos(8 * t + phase)], axis=-1)
    dq = np.concatenate([2.4 * np.cos(8 * t + phase), -3.2 * np.sin(8 * t + phase)], axis=-1)
    current = 0.4 * rng.standard_normal((n, 4, 2))
    gyro = 0.05 * rng.standard_normal((n, 3))
    accel = np.array([0.0, 0.0, 9.81]) + 0.3 * rng.standard_normal((n, 3))
    return SensorBlock(q, dq, current, gyro, accel)


def test_inputs_and_outputs_shapes():
    stream = CorrectionInputs(ROBOT, 0.002, 0.72)
    first, _ = stream(walking_block(1))
    x, q = stream(walking_block(12, 1))
    assert first.shape == (1, 4, N_INPUTS) and x.shape == (12, 4, N_INPUTS)
    assert q.shape == (12, 4, 2) and np.all(np.isfinite(x))
    assert np.allclose(x[:, :, -4:], np.eye(4))  # the leg's one-hot
    block = walking_block(12, 1)
    tau = 0.72 * block.current
    assert np.allclose(x[:, :, 0:2], block.q) and np.allclose(x[:, :, 2:4], block.dq)
    assert np.allclose(x[:, :, 4:6], tau)
    assert np.allclose(x[1:, :, 10:12], np.diff(block.dq, axis=0))  # the 1-tick changes
    assert np.allclose(x[1:, :, 12:14], np.diff(tau, axis=0))
    assert np.allclose(x[4:, :, 18:20], block.dq[4:] - block.dq[:-4])  # the 4-tick ones
    model = Correction.load(hybrid_path(500.0))
    out = model(x)
    assert out.shape == (12, 4, 2) and np.all(np.isfinite(out))
    assert np.all(np.abs(out) <= model.clip + 1e-12)
    assert model(x[0, 0]).shape == (2,)


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_shipped_file_loads_and_registry_builds_it(rate):
    path = hybrid_path(rate)
    assert path.stat().st_size < 200_000
    model = Correction.load(path)
    assert model.threshold.shape == (2,) and np.all(model.threshold > 0)
    assert model.meta["data"]["seeds"][1] <= 1020  # trained on the training seeds only
    assert model.meta.get("control_hz", rate) == rate and len(model.lags) == 3
    assert "momentum-hybrid" in BUILTIN_ESTIMATORS and "momentum-hybrid" in estimator_names()
    est = make_estimator("momentum-hybrid", rate)
    assert est.name == "momentum-hybrid" and not est.has_std
    assert isinstance(est.inner, MomentumHybrid)
    assert np.allclose(est.threshold, model.threshold)
    assert est.inner._inputs is None or est.inner._inputs.lags == model.lags
    with pytest.raises(FileNotFoundError, match="no shipped momentum-hybrid"):
        hybrid_path(123.0)


def test_protocol_finite_and_nan_inputs():
    est = make_estimator("momentum-hybrid", 500.0)  # CheckedEstimator: shapes, finiteness
    est.reset(walking_block(1), ROBOT)
    for i in range(6):
        block = walking_block(12, 1 + 12 * i, seed=i)
        if i >= 2:
            for name in ("q", "dq", "current", "gyro", "accel"):
                value = getattr(block, name)
                value[::3] = np.nan
        out = est.run(block)
        assert out.detected.dtype == np.bool_
        for value in (out.force, out.force_magnitude, out.detail.residual):
            assert np.all(np.isfinite(value))
    # a stream NaN from its very first tick
    est.reset(SensorBlock(*(np.full_like(getattr(walking_block(1), n), np.nan) for n in
                            ("q", "dq", "current", "gyro", "accel"))), ROBOT)
    out = est.run(walking_block(5, 1))
    assert np.all(np.isfinite(out.force))


def test_correction_narrows_free_swing_residual_on_a_held_out_episode():
    from estimator_lab.hybrid_ablation import free_mask, run_estimator
    from estimator_lab.momentum_calibration import collect

    # seed 5000: neither a training seed (1000..1019) nor a test course
    ep = collect(range(5000, 5001), 500.0, 60, groups=("random",))[0]
    free = free_mask(ep, 500.0)
    assert free.sum() > 500
    hybrid = make_estimator("momentum-hybrid", 500.0)
    raw = run_estimator(hybrid, ep, raw=True)[2][free]  # the observer at the hybrid's gain
    corrected = run_estimator(hybrid, ep)[2][free]
    # the correction narrows both joints' free-swing residual by at least 10 %
    assert np.all(corrected.std(0) < 0.9 * raw.std(0))
    assert np.all(np.quantile(np.abs(corrected), 0.99, 0) < np.quantile(np.abs(raw), 0.99, 0))
