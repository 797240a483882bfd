"""The moving body as a torque-model input, and the state-dependent threshold (pure pieces)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from estimator.ann import INPUT_SETS, TorqueModel
from estimator.body import (
    ALPHA_WINDOW,
    REST_FEATURES,
    gyro_history,
    leg_body_features,
    resting_features,
)
from estimator.calibrate import envelope, threshold_features
from estimator.dataset import NoLoadDataset, concatenate, window_acceleration
from estimator.pipeline import ImpactEstimator
from estimator.train import build_mlp, export
from estimator.ukf import FilterParams

DT = 1e-3
HIPS = np.array([[0.2, 0.1, 0.0], [0.2, -0.1, 0.0], [-0.2, 0.1, 0.0], [-0.2, -0.1, 0.0]])


def test_resting_body_reads_gravity_at_every_hip() -> None:
    gyro, accel = np.zeros((5, 3)), np.tile([0.0, 0.0, 9.81], (5, 1))
    features = leg_body_features(gyro, accel, HIPS, DT)
    np.testing.assert_allclose(features, resting_features(5), atol=1e-12)


def test_pitching_body_loads_front_and_hind_hips_oppositely() -> None:
    # Constant pitch acceleration alpha_y: alpha x r puts -alpha r_x on z.
    alpha = 20.0
    gyro = np.zeros((12, 3))
    gyro[:, 1] = alpha * DT * np.arange(12)
    accel = np.tile([0.0, 0.0, 9.81], (12, 1))
    features = leg_body_features(gyro, accel, HIPS, DT)
    np.testing.assert_allclose(features[ALPHA_WINDOW:, :, 3], alpha)
    w = gyro[-1, 1]
    # Front hip (r_x = +0.2): z = 9.81 - 0.2 alpha; x gets the centripetal -w^2 r_x.
    np.testing.assert_allclose(features[-1, 0, 1], 9.81 - 0.2 * alpha, atol=1e-9)
    np.testing.assert_allclose(features[-1, 2, 1], 9.81 + 0.2 * alpha, atol=1e-9)
    np.testing.assert_allclose(features[-1, 0, 0], -w**2 * 0.2, atol=1e-12)
    np.testing.assert_allclose(features[-1, :, 2], w)


def test_blocks_with_history_equal_one_long_block() -> None:
    rng = np.random.default_rng(1)
    gyro, accel = rng.normal(0, 0.3, (30, 3)), rng.normal(0, 2.0, (30, 3))
    whole = leg_body_features(gyro, accel, HIPS, DT)
    history, parts = None, []
    for lo, hi in ((0, 1), (1, 7), (7, 30)):
        parts.append(leg_body_features(gyro[lo:hi], accel[lo:hi], HIPS, DT,
                                       None if history is None else history))
        history = gyro_history(history if lo else np.repeat(gyro[:1], ALPHA_WINDOW, 0),
                               gyro[lo:hi])
    np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-12)


def test_body_features_reject_wrong_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(ticks, 3\)"):
        leg_body_features(np.zeros((4, 2)), np.zeros((4, 2)), HIPS, DT)
    with pytest.raises(ValueError, match="hip_offsets"):
        leg_body_features(np.zeros((4, 3)), np.zeros((4, 3)), HIPS[:, :2], DT)


def test_envelope_covers_every_sample_and_finds_the_slope() -> None:
    rng = np.random.default_rng(0)
    speed = rng.uniform(0, 10, 4000)
    unused = rng.uniform(0, 5, 4000)
    gap = (0.2 + 0.05 * speed) * rng.uniform(0.0, 1.0, 4000)
    features = np.stack([speed, unused, np.zeros(4000)], axis=1)
    base, slopes = envelope(features, gap, rng, max_rows=1000)
    bound = base + features @ slopes
    assert np.all(bound >= gap - 1e-9)
    assert slopes[2] == 0.0
    # Lower on average than the fixed rule (the largest gap everywhere).
    assert bound.mean() < 0.8 * gap.max()
    assert slopes[0] > 0.02 and slopes[1] < 0.01


def zero_model(input_set: str) -> TorqueModel:
    """A model whose T_p is 0 whatever the inputs (all weights 0)."""
    names = INPUT_SETS[input_set]
    mlp = build_mlp(len(names), (8, 8))
    with torch.no_grad():
        for p in mlp.parameters():
            p.zero_()
    stats = {"input_mean": np.zeros(len(names)), "input_std": np.ones(len(names)),
             "output_mean": np.zeros(2), "output_std": np.ones(2)}
    metadata = {"input_names": list(names), "input_set": input_set,
                "motor": {"torque_constant": 0.08, "gear_ratio": 9.0}}
    return export(mlp, stats, metadata)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_state_threshold_rises_with_speed_and_body_motion(backend) -> None:
    model = zero_model("body")
    n_slopes = len(INPUT_SETS["body"]) - 2
    slopes = np.zeros((2, n_slopes))
    slopes[:, 0] = slopes[:, 1] = 0.1  # per rad/s of |dq_hip|, |dq_knee|
    slopes[:, 5] = 0.05  # per m/s^2 of |hip_force_z - 9.81|
    params = FilterParams((0.05, 0.05), (0.05, 0.05), threshold=(0.5, 0.5),
                          threshold_slopes=tuple(map(tuple, slopes)))
    est = ImpactEstimator(model, params, batch_shape=(3,), measurement="torque",
                          backend=backend)
    q = np.tile([0.3, -0.6], (3, 1))
    est.reset(q, np.zeros((3, 2)))
    dq = np.array([[0.0, 0.0], [6.0, 6.0], [0.0, 0.0]])
    body = np.tile(REST_FEATURES, (3, 1))
    body[2, 1] += 20.0  # the body lurching up at 2 g
    ticks = 200
    result = est.run(np.repeat(q[None], ticks, 0), np.repeat(dq[None], ticks, 0),
                     np.ones((ticks, 3, 2)), body=np.repeat(body[None], ticks, 0))
    np.testing.assert_allclose(result.threshold[-1, 0], 0.5)
    np.testing.assert_allclose(result.threshold[-1, 1], 0.5 + 0.1 * 12)
    np.testing.assert_allclose(result.threshold[-1, 2], 0.5 + 0.05 * 20)
    # The same 1 N*m gap: an impact at rest, within the no-load spread when moving.
    assert result.detected[-1].tolist() == [True, False, False]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_missing_body_reading_holds_the_leg(backend) -> None:
    model = zero_model("body")
    params = FilterParams((0.05, 0.05), (0.05, 0.05), threshold=(0.5, 0.5))
    est = ImpactEstimator(model, params, batch_shape=(2,), measurement="torque",
                          backend=backend)
    q = np.tile([0.3, -0.6], (2, 1))
    est.reset(q, np.zeros((2, 2)))
    body = np.tile(REST_FEATURES, (10, 2, 1))
    body[5:, 1, 0] = np.nan
    result = est.run(np.repeat(q[None], 10, 0), np.zeros((10, 2, 2)), np.zeros((10, 2, 2)),
                     body=body)
    for name in ("force", "predicted_torque", "filtered_torque", "threshold"):
        assert np.all(np.isfinite(getattr(result, name))), name
    assert result.measurement_used[:, 0].all()
    assert not result.measurement_used[5:, 1].any()


def test_body_model_needs_body_features() -> None:
    est = ImpactEstimator(zero_model("body"), FilterParams((0.05,) * 2, (0.05,) * 2, (0.5,) * 2),
                          batch_shape=(4,))
    est.reset(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="IMU"):
        est.step(np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2)))
    plain = ImpactEstimator(zero_model("extended"),
                            FilterParams((0.05,) * 2, (0.05,) * 2, (0.5,) * 2))
    plain.reset(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="no body features"):
        plain.step(np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2)), body=np.zeros((4, 4)))


def test_threshold_features_exclude_joint_acceleration() -> None:
    model = zero_model("body")
    inputs = np.arange(10.0)[None]
    features = threshold_features(model, inputs)
    names = INPUT_SETS["body"][2:]
    assert features[0, names.index("ddq_hip")] == 0.0
    assert features[0, names.index("dq_hip")] == 2.0
    assert features[0, names.index("hip_force_z")] == pytest.approx(abs(7.0 - 9.81))


def test_concatenate_keeps_segments_apart_and_masks() -> None:
    def part(n, usable):
        arrays = {k: np.zeros((n, 4, 2)) for k in ("q", "dq", "ddq", "commanded_torque",
                                                    "current", "measured_current",
                                                    "measured_torque")}
        return NoLoadDataset(arrays, np.zeros((n, 4), np.int64), np.full((n, 4), "swing"),
                             {"kind": "x"}, body=np.zeros((n, 4, 4)), usable=usable)
    both = concatenate([part(3, None), part(2, np.zeros((2, 4), bool))])
    assert both.n_ticks == 5 and both.body.shape == (5, 4, 4)
    assert both.flat_usable().sum() == 12
    assert set(both.segment[:3].ravel()) == {0} and set(both.segment[3:].ravel()) == {1}


class _AccelerationAsTorque:
    """T_p = the model's acceleration input (rad/s^2 read as N*m): exposes what the
    estimator feeds a model."""

    n_inputs = 6
    torque_per_amp = 1.0

    def __init__(self, window: int) -> None:
        self.metadata = {"input_names": list(INPUT_SETS["extended"]), "accel_window": window}

    def predict_torque(self, inputs: np.ndarray) -> np.ndarray:
        return np.asarray(inputs)[..., 4:6].copy()


@pytest.mark.parametrize("window", [1, 4])
def test_acceleration_input_is_the_windowed_difference(window) -> None:
    rng = np.random.default_rng(window)
    ticks = 40
    dq = np.cumsum(rng.normal(0, 0.05, (ticks, 4, 2)), axis=0)
    q = 0.3 + np.cumsum(dq, axis=0) * DT
    est = ImpactEstimator(_AccelerationAsTorque(window), FilterParams((0.1,) * 2, (0.1,) * 2,
                                                                     (1e9,) * 2),
                          batch_shape=(4,), measurement="torque", backend="numpy")
    est.reset(q[0], dq[0])
    result = est.run(q[1:], dq[1:], np.zeros((ticks - 1, 4, 2)))
    expected = window_acceleration(dq, window, DT)[1:]
    np.testing.assert_allclose(result.predicted_torque[window:], expected[window:], rtol=1e-9)


def test_body_features_equal_the_cross_product_formula() -> None:
    """The written-out components against f + alpha x r + omega x (omega x r) by np.cross,
    and the stream helper against one long block."""
    from estimator.body import BodyFeatureStream

    rng = np.random.default_rng(7)
    gyro, accel, r = rng.normal(size=(30, 3)), rng.normal(size=(30, 3)), rng.normal(size=(4, 3))
    out = leg_body_features(gyro, accel, r, 1e-3)
    padded = np.concatenate([np.repeat(gyro[:1], ALPHA_WINDOW, 0), gyro])
    alpha = (padded[ALPHA_WINDOW:] - padded[:-ALPHA_WINDOW]) / (ALPHA_WINDOW * 1e-3)
    hip = (accel[:, None] + np.cross(alpha[:, None], r[None])
           + np.cross(gyro[:, None], np.cross(gyro[:, None], r[None])))
    np.testing.assert_allclose(out[..., 0], hip[..., 0], atol=1e-9)
    np.testing.assert_allclose(out[..., 1], hip[..., 2], atol=1e-9)
    np.testing.assert_allclose(out[..., 3], alpha[:, None, 1].repeat(4, 1), atol=1e-9)
    stream = BodyFeatureStream(r, 1e-3)
    parts = [stream(gyro[i:i + 7], accel[i:i + 7]) for i in range(0, 30, 7)]
    np.testing.assert_allclose(np.concatenate(parts), out, atol=1e-9)


@pytest.mark.parametrize("ticks", [1, 3, 5, 25])
def test_compiled_body_features_equal_the_numpy_formula(ticks):
    from estimator.body import leg_body_features_reference

    rng = np.random.default_rng(ticks)
    gyro, accel = rng.normal(0, 2, (2, ticks, 3))
    hips, previous = rng.normal(0, 0.2, (4, 3)), rng.normal(0, 2, (4, 3))
    for before in (None, previous):
        np.testing.assert_array_equal(
            leg_body_features(gyro, accel, hips, 1e-3, before),
            leg_body_features_reference(gyro, accel, hips, 1e-3, before))


def test_windows_keep_their_span_in_time_at_other_rates():
    from estimator.body import alpha_window
    from estimator.pipeline import accel_window_ticks

    assert alpha_window(1e-3) == 4 and alpha_window(2e-3) == 2 and alpha_window(1e-2) == 1
    trained_at_1khz = {"accel_window": 4, "dataset": {"control_rate_hz": 1000.0}}
    assert accel_window_ticks(trained_at_1khz, 1e-3) == 4
    assert accel_window_ticks(trained_at_1khz, 2e-3) == 2
    assert accel_window_ticks({"accel_window": 2, "dataset": {"control_rate_hz": 500.0}},
                              1e-3) == 4
    assert accel_window_ticks({}, 1e-3) == 1  # a model without one differences one tick
