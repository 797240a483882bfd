"""``ImpactEstimator``: behaviour on synthetic contacts, gaps, bad input, modes and batching.

A small random ``TorqueModel`` stands in for the shipped ANN, so every expected value is known:
with measured current = ``model.predict_current(inputs)`` the measured and predicted torques
are equal, and a contact is an offset added to the measurement.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from estimator.ann import INPUT_SETS, TorqueModel, make_inputs
from estimator.kinematics import jacobian
from estimator.pipeline import (
    ImpactEstimator,
    ImpactResult,
    calibration_path,
    load_calibration,
)
from estimator.tick import TickOutputs
from estimator.train import build_mlp, export
from estimator.ukf import FilterParams, paper_params

DT = 1e-3
TORQUE_PER_AMP = 0.08 * 9.0
# Measurement noise 0.05 N*m with a threshold that pure noise never crosses.
QUIET = FilterParams(sigma_process=(0.02, 0.02), sigma_measurement=(0.1, 0.1),
                     threshold=(0.2, 0.2))
FLOAT_FIELDS = ("force", "force_magnitude", "intensity", "predicted_torque", "filtered_torque",
                "measured_torque", "covariance")
BOOL_FIELDS = ("detected", "measurement_used", "active")
BACKENDS = ("numpy", "numba")


def random_model(input_set: str = "paper", seed: int = 0) -> TorqueModel:
    torch.manual_seed(seed)
    names = INPUT_SETS[input_set]
    n = len(names)
    stats = {
        "input_mean": np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0])[:n],
        "input_std": np.array([0.5, 0.5, 3.0, 3.0, 50.0, 50.0])[:n],
        "output_mean": np.array([0.2, -0.3]),
        "output_std": np.array([1.0, 0.6]),
    }
    metadata = {
        "input_names": list(names),
        "motor": {"torque_constant": 0.08, "gear_ratio": 9.0},
        "input_set": input_set,
    }
    return export(build_mlp(n, (16, 16)), stats, metadata)


@pytest.fixture(scope="module")
def model() -> TorqueModel:
    return random_model()


def swing(rng: np.random.Generator, n: int, shape: tuple[int, ...]):
    """Smooth joint trajectories q (n, *shape, 2) rad and their rates dq, rad/s."""
    t = (np.arange(n) * DT)[(slice(None),) + (None,) * (len(shape) + 1)]
    amp = rng.uniform(0.1, 0.4, shape + (2,))
    freq = rng.uniform(0.5, 2.0, shape + (2,))
    phase = rng.uniform(0, 2 * np.pi, shape + (2,))
    centre = np.array([0.0, 1.3])
    w = 2 * np.pi * freq
    return centre + amp * np.sin(w * t + phase), amp * w * np.cos(w * t + phase)


def exact_current(model: TorqueModel, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    return model.predict_current(make_inputs(q, dq))


def run(est: ImpactEstimator, q, dq, current, reset_at=(0,)) -> list[ImpactResult]:
    """Step through a record; ``reset`` at the listed ticks (the first tick is only a reset)."""
    out = []
    for k in range(q.shape[0]):
        if k in reset_at:
            est.reset(q[k], dq[k])
            if k == 0:
                continue
        out.append(est.step(q[k], dq[k], current[k]))
    return out


def stack(results: list[ImpactResult], name: str) -> np.ndarray:
    return np.array([getattr(r, name) for r in results])


def assert_no_nan(results: list[ImpactResult]) -> None:
    for name in FLOAT_FIELDS:
        if name == "measured_torque":
            continue
        assert np.all(np.isfinite(stack(results, name))), name


def static_pose(legs: int = 4) -> np.ndarray:
    return np.stack([np.linspace(-0.4, 0.4, legs), np.linspace(0.8, 1.8, legs)], axis=-1)


# --------------------------------------------------------------------------- no contact


@pytest.mark.parametrize("params", [paper_params(), QUIET], ids=["paper", "quiet"])
def test_no_contact_no_detection(model, params) -> None:
    q, dq = swing(np.random.default_rng(0), 800, (4,))
    est = ImpactEstimator(model, params, batch_shape=(4,))
    results = run(est, q, dq, exact_current(model, q, dq))
    assert len(results) == 799
    assert not stack(results, "detected").any()
    np.testing.assert_array_equal(stack(results, "force"), 0.0)
    np.testing.assert_array_equal(stack(results, "intensity"), 0.0)
    assert stack(results, "measurement_used").all() and stack(results, "active").all()
    tp = stack(results, "predicted_torque")
    np.testing.assert_allclose(tp, model.predict_torque(make_inputs(q, dq))[1:], rtol=1e-12)
    np.testing.assert_allclose(stack(results, "filtered_torque"), tp, atol=1e-9)
    np.testing.assert_allclose(stack(results, "measured_torque"), tp, rtol=1e-12)
    # The trajectory really moves the model output.
    assert np.ptp(tp, axis=0).min() > 0.01


def test_measurement_in_torque_equals_current(model) -> None:
    rng = np.random.default_rng(1)
    q, dq = swing(rng, 300, (4,))
    current = exact_current(model, q, dq) + rng.normal(0, 0.3, q.shape)
    a = run(ImpactEstimator(model, QUIET, (4,)), q, dq, current)
    b = run(ImpactEstimator(model, QUIET, (4,), measurement="torque"), q, dq,
            current * TORQUE_PER_AMP)
    for name in ("filtered_torque", "force", "covariance"):
        np.testing.assert_allclose(stack(a, name), stack(b, name), rtol=1e-12, atol=1e-12)


def test_extended_model_uses_finite_difference_acceleration() -> None:
    ext = random_model("extended", seed=1)
    est = ImpactEstimator(ext, QUIET, batch_shape=(4,), dt=DT)
    assert est.uses_acceleration
    q, dq = swing(np.random.default_rng(2), 50, (4,))
    ddq = np.diff(dq, axis=0, prepend=dq[:1]) / DT
    current = ext.predict_current(make_inputs(q, dq, ddq))
    results = run(est, q, dq, current)
    np.testing.assert_allclose(stack(results, "predicted_torque"),
                               current[1:] * TORQUE_PER_AMP, rtol=1e-10, atol=1e-12)
    assert not stack(results, "detected").any()


# --------------------------------------------------------------------------- a contact


def test_step_offset_is_detected_with_the_force_direction(model) -> None:
    """A static leg feels a constant foot force from tick N on: detected, and F ~ f."""
    n, onset = 1200, 300
    q0 = static_pose()
    q = np.broadcast_to(q0, (n, 4, 2)).copy()
    dq = np.zeros_like(q)
    f = np.array([[5.0, 40.0], [-10.0, 30.0], [15.0, 20.0], [0.0, -25.0]])  # N, (x, z)
    d_t = -np.einsum("lji,lj->li", jacobian(q0), f)  # the motors' surplus torque, N*m
    current = exact_current(model, q, dq)
    current[onset:] += d_t / TORQUE_PER_AMP
    est = ImpactEstimator(model, paper_params(), batch_shape=(4,))
    results = run(est, q, dq, current)
    detected = stack(results, "detected")  # index k is tick k + 1
    assert not detected[: onset - 1].any()
    first = np.argmax(detected, axis=0) + 1
    assert np.all(first >= onset) and np.all(first <= onset + 20), first
    assert detected[onset + 20 :].all()
    force = stack(results, "force")
    assert np.all(force[: onset - 1] == 0.0)
    # Every detected tick points the same way as -J^-T dT, component by component.
    nz = np.abs(f) > 1.0
    after = force[onset + 20 :]
    assert np.all((np.sign(after) == np.sign(f))[:, nz])
    # Converged: the dead band (0.01 N*m) costs well under 1 N.
    np.testing.assert_allclose(force[-1], f, atol=1.0)
    norms = np.linalg.norm(force[-1], axis=-1) * np.linalg.norm(f, axis=-1)
    cos = np.sum(force[-1] * f, -1) / norms
    assert np.all(cos > 0.999)
    np.testing.assert_allclose(stack(results, "force_magnitude")[-1], np.linalg.norm(f, axis=-1),
                               atol=1.0)
    np.testing.assert_allclose(stack(results, "intensity")[-1], np.abs(d_t) / 0.25, atol=0.1)
    # The filter smooths: it takes many ticks to reach the offset (gain ~0.047 per tick).
    gap = stack(results, "filtered_torque") - stack(results, "predicted_torque")
    assert np.all(np.abs(gap[onset]) < 0.2 * np.abs(d_t))


def test_step_offset_on_a_moving_leg_is_detected(model) -> None:
    rng = np.random.default_rng(3)
    n, onset = 1500, 700
    q, dq = swing(rng, n, (4,))
    current = exact_current(model, q, dq) + rng.normal(0, 0.05, q.shape) / TORQUE_PER_AMP
    offset = np.array([[2.0, 1.0], [-1.5, 0.5], [1.0, -2.0], [-1.0, -1.0]])  # N*m
    current[onset:] += offset / TORQUE_PER_AMP
    results = run(ImpactEstimator(model, QUIET, batch_shape=(4,)), q, dq, current)
    detected = stack(results, "detected")
    assert not detected[: onset - 1].any()
    assert detected[onset + 30 :].all()
    # The force is -J(q)^-T of the dead-banded gap at each tick's pose.
    excess = np.sign(offset) * (np.abs(offset) - 0.2)
    expected = -np.linalg.solve(np.swapaxes(jacobian(q[-1]), -1, -2), excess[..., None])[..., 0]
    np.testing.assert_allclose(stack(results, "force")[-1], expected, rtol=0.05, atol=0.3)


# --------------------------------------------------------------------------- missing data


def test_missing_and_non_finite_samples(model) -> None:
    rng = np.random.default_rng(4)
    n = 900
    q, dq = swing(rng, n, (4,))
    clean = exact_current(model, q, dq) + rng.normal(0, 0.05, q.shape) / TORQUE_PER_AMP
    gappy = clean.copy()
    gappy[200:230, 1] = np.nan  # a 30-tick dropout of leg 1
    gappy[210, 2, 0] = np.inf
    gappy[215, 3, 1] = -np.inf
    gappy[240, 0] = [np.nan, 0.0]
    q_bad = q.copy()
    q_bad[260, 2, 1] = np.nan  # an encoder dropout
    dq_bad = dq.copy()
    dq_bad[270, 3, 0] = np.inf
    expect_unused = np.zeros((n, 4), bool)
    expect_unused[200:230, 1] = True
    expect_unused[[210, 215, 240, 260, 270], [2, 3, 0, 2, 3]] = True

    ref = run(ImpactEstimator(model, QUIET, (4,)), q, dq, clean)
    est = ImpactEstimator(model, QUIET, (4,))
    est.reset(q[0], dq[0])
    out = []
    for k in range(1, n):
        current = gappy[k]
        if k == 250:  # a missing sample as Python None
            current = [[None, None], *current[1:].tolist()]
            expect_unused[k, 0] = True
        out.append(est.step(q_bad[k], dq_bad[k], current))

    used = stack(out, "measurement_used")
    np.testing.assert_array_equal(used, ~expect_unused[1:])
    # Per joint: T_m is NaN exactly where that joint's reading (or the leg's encoder) was bad;
    # the other joint's good reading is kept and fused.
    expect_missing = ~np.isfinite(gappy).copy()
    expect_missing[250, 0] = True
    expect_missing[260, 2] = expect_missing[270, 3] = True  # encoder dropouts: both joints
    measured = stack(out, "measured_torque")
    np.testing.assert_array_equal(np.isnan(measured), expect_missing[1:])
    assert not expect_missing[240, 0, 1] and np.isfinite(measured[239, 0, 1])
    assert_no_nan(out)
    assert not stack(out, "detected").any()  # a gap is no contact
    # The variance grows through the gap and shrinks back once data returns.
    var = stack(out, "covariance")[:, 1, 0, 0]
    assert var[228] > 5 * var[198]
    # Recovered: equal to the run without gaps a few hundred ticks later.
    for name in FLOAT_FIELDS + BOOL_FIELDS:
        np.testing.assert_allclose(stack(out, name)[500:], stack(ref, name)[500:],
                                   rtol=1e-9, atol=1e-9, err_msg=name)


def test_encoder_dropout_with_the_acceleration_model() -> None:
    """A NaN joint rate must not reach the next tick's finite-difference acceleration."""
    ext = random_model("extended", seed=2)
    rng = np.random.default_rng(8)
    n = 600
    q, dq = swing(rng, n, (4,))
    ddq = np.diff(dq, axis=0, prepend=dq[:1]) / DT
    current = ext.predict_current(make_inputs(q, dq, ddq)) + rng.normal(0, 0.02, q.shape)
    q_bad, dq_bad = q.copy(), dq.copy()
    dq_bad[100, 0, 1] = np.nan
    dq_bad[150:153, 1] = np.inf
    q_bad[200, 2, 0] = np.nan
    ref = run(ImpactEstimator(ext, QUIET, (4,)), q, dq, current)
    out = run(ImpactEstimator(ext, QUIET, (4,)), q_bad, dq_bad, current)
    assert_no_nan(out)
    used = stack(out, "measurement_used")
    assert not used[99, 0] and not used[149:152, 1].any() and not used[199, 2]
    assert used.sum() == used.size - 5
    for name in FLOAT_FIELDS:
        np.testing.assert_allclose(stack(out, name)[400:], stack(ref, name)[400:],
                                   rtol=1e-9, atol=1e-9, err_msg=name)


def test_encoder_dropout_during_contact_holds_the_force(model) -> None:
    """The force mapping keeps the last good pose, not q = 0 (the singular straight leg)."""
    q, dq = static_pose(), np.zeros((4, 2))
    current = exact_current(model, q, dq) + np.array([1.0, -1.0]) / TORQUE_PER_AMP
    est = ImpactEstimator(model, QUIET, (4,))
    est.reset(q, dq)
    for _ in range(300):
        before = est.step(q, dq, current)
    q_bad = q.copy()
    q_bad[1, 0] = np.nan
    during = est.step(q_bad, dq, current)
    assert not during.measurement_used[1] and during.detected[1]
    np.testing.assert_allclose(during.force[1], before.force[1], rtol=1e-6)


def test_gap_during_contact_keeps_the_estimate_and_recovers(model) -> None:
    n, onset = 900, 200
    q = np.broadcast_to(static_pose(), (n, 4, 2)).copy()
    dq = np.zeros_like(q)
    current = exact_current(model, q, dq)
    current[onset:] += np.array([1.0, -1.0]) / TORQUE_PER_AMP
    gappy = current.copy()
    gappy[400:450] = np.nan
    ref = run(ImpactEstimator(model, QUIET, (4,)), q, dq, current)
    out = run(ImpactEstimator(model, QUIET, (4,)), q, dq, gappy)
    assert_no_nan(out)
    detected = stack(out, "detected")
    assert detected[399:449].all()  # prediction only: the contact estimate is held
    np.testing.assert_allclose(stack(out, "filtered_torque")[399:449],
                               np.broadcast_to(stack(out, "filtered_torque")[398], (50, 4, 2)),
                               rtol=1e-12)
    np.testing.assert_allclose(stack(out, "force")[-100:], stack(ref, "force")[-100:],
                               rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("backend", BACKENDS)
def test_wrong_shapes_units_and_order(model, backend) -> None:
    est = ImpactEstimator(model, QUIET, batch_shape=(4,), backend=backend)
    q, dq = static_pose(), np.zeros((4, 2))
    with pytest.raises(RuntimeError, match="reset"):
        est.step(q, dq, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        est.reset(q[:3], dq[:3])
    est.reset(q, dq)
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        est.step(q[:, :1], dq, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        est.step(q, dq.reshape(8), np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        est.step(q, dq, np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        est.step(q[None], dq, np.zeros((4, 2)))
    degrees = q.copy()
    degrees[0] = [90.0, 45.0]
    with pytest.raises(ValueError, match="rad"):
        est.step(degrees, dq, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="rad"):
        est.reset(degrees, dq)
    with pytest.raises(ValueError, match="rad/s"):
        est.step(q, np.full((4, 2), 3000.0), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        est.reset(np.full((4, 2), np.nan), dq)
    # A rejected tick changed nothing: the estimator goes on as if it never happened.
    clean = ImpactEstimator(model, QUIET, batch_shape=(4,), backend=backend)
    clean.reset(q, dq)
    current = exact_current(model, q, dq) + 0.3
    np.testing.assert_array_equal(est.step(q, dq, current).filtered_torque,
                                  clean.step(q, dq, current).filtered_torque)
    batched = ImpactEstimator(model, QUIET, batch_shape=(16, 4), backend=backend)
    with pytest.raises(ValueError, match=r"\(16, 4, 2\)"):
        batched.reset(q, dq)
    batched.reset(np.broadcast_to(q, (16, 4, 2)), np.zeros((16, 4, 2)))
    with pytest.raises(ValueError, match=r"\(16, 4, 2\)"):
        batched.step(q, dq, np.zeros((4, 2)))
    for bad in ({"mode": "stance"}, {"measurement": "volts"}, {"dt": 0.0}, {"backend": "gpu"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ImpactEstimator(model, QUIET, **bad)


# --------------------------------------------------------------------------- modes


def contact_record(model, n=1400, on=300, off=700):
    q = np.broadcast_to(static_pose(), (n, 4, 2)).copy()
    dq = np.zeros_like(q)
    current = exact_current(model, q, dq)
    current[on:off, :2] += np.array([1.5, -1.0]) / TORQUE_PER_AMP  # legs 0 and 1 only
    return q, dq, current


def test_swing_mode_latches_until_reset(model) -> None:
    on, off, restart = 300, 700, 1000
    q, dq, current = contact_record(model, on=on, off=off)
    est = ImpactEstimator(model, QUIET, batch_shape=(4,), mode="swing")
    results = run(est, q, dq, current, reset_at=(0, restart))
    detected, active = stack(results, "detected"), stack(results, "active")
    first = np.argmax(detected[:, 0])
    assert on - 1 <= first < on + 30
    # Legs 0, 1 latch from their first detection through the offset's end until the reset.
    assert detected[first : restart - 1, :2].all()
    assert not active[first : restart - 1, :2].any()
    assert active[: first, :2].all()
    force = stack(results, "force")
    latched_force = force[first, 0]
    assert np.all(latched_force != 0)
    np.testing.assert_array_equal(force[first : restart - 1, 0],
                                  np.broadcast_to(latched_force, (restart - 1 - first, 2)))
    # Legs 2, 3 never touched anything and keep filtering.
    assert not detected[:, 2:].any() and active[:, 2:].all()
    assert stack(results, "measurement_used")[:, 2:].all()
    # After the reset the legs run again and see no contact.
    assert not detected[restart - 1 :].any() and active[restart - 1 :].all()


def test_swing_mode_masked_reset_unlatches_only_masked_legs(model) -> None:
    q, dq, current = contact_record(model, off=1400)
    est = ImpactEstimator(model, QUIET, batch_shape=(4,), mode="swing")
    run(est, q[:600], dq[:600], current[:600])
    r = est.step(q[600], dq[600], current[600])
    np.testing.assert_array_equal(r.detected, [True, True, False, False])
    est.reset(q[600], dq[600], mask=np.array([True, False, False, False]))
    r = est.step(q[601], dq[601], current[601] * 0 + exact_current(model, q[601], dq[601]))
    np.testing.assert_array_equal(r.detected, [False, True, False, False])
    np.testing.assert_array_equal(r.active, [True, False, True, True])


def test_continuous_mode_keeps_filtering(model) -> None:
    on, off = 300, 700
    q, dq, current = contact_record(model, on=on, off=off)
    est = ImpactEstimator(model, QUIET, batch_shape=(4,), mode="continuous")
    results = run(est, q, dq, current)
    detected, active = stack(results, "detected"), stack(results, "active")
    assert active.all() and stack(results, "measurement_used").all()
    assert detected[on + 30 : off - 1, :2].all()
    assert not detected[off + 100 :].any()  # the detection clears once the contact ends
    assert not detected[:, 2:].any()
    force = stack(results, "force")[:, 0]
    assert np.all(np.diff(np.linalg.norm(force[on : on + 30], axis=-1)) >= 0)  # builds up
    np.testing.assert_array_equal(force[off + 100 :], 0.0)


# --------------------------------------------------------------------------- batching


@pytest.mark.parametrize("mode", ["continuous", "swing"])
def test_batched_envs_equal_separate_estimators(model, mode) -> None:
    rng = np.random.default_rng(5)
    n, envs = 400, 16
    q, dq = swing(rng, n, (envs, 4))
    current = exact_current(model, q, dq) + rng.normal(0, 0.05, q.shape) / TORQUE_PER_AMP
    on = rng.integers(50, 300, (envs, 4))
    hit = rng.random((envs, 4)) < 0.5
    ticks = np.arange(n)[:, None, None]
    current += ((ticks >= on) & hit)[..., None] * rng.normal(0, 2.0, (envs, 4, 2)) / 0.72
    current[rng.random((n, envs, 4)) < 0.02] = np.nan
    batched = run(ImpactEstimator(model, QUIET, (envs, 4), mode=mode), q, dq, current)
    assert batched[0].force.shape == (envs, 4, 2)
    assert batched[0].covariance.shape == (envs, 4, 2, 2)
    assert batched[0].detected.shape == (envs, 4)
    assert stack(batched, "detected").any() and not stack(batched, "detected").all()
    for e in range(envs):
        single = run(ImpactEstimator(model, QUIET, (4,), mode=mode), q[:, e], dq[:, e],
                     current[:, e])
        for name in FLOAT_FIELDS:
            np.testing.assert_allclose(stack(batched, name)[:, e], stack(single, name),
                                       rtol=1e-12, atol=1e-12, err_msg=name)
        for name in BOOL_FIELDS:
            np.testing.assert_array_equal(stack(batched, name)[:, e], stack(single, name),
                                          err_msg=name)


# --------------------------------------------------------------------------- backends


@pytest.mark.parametrize("input_set", ["paper", "extended"])
@pytest.mark.parametrize("mode", ["continuous", "swing"])
@pytest.mark.parametrize("shape", [(), (4,), (2, 4)], ids=["one-leg", "4", "2x4"])
def test_numba_backend_equals_numpy(input_set, mode, shape) -> None:
    """Every field of every tick, through contacts, gaps, dropouts and masked restarts."""
    torque_model = random_model(input_set, seed=3)
    rng = np.random.default_rng(9)
    n = 700
    q, dq = swing(rng, n, shape)
    ddq = np.diff(dq, axis=0, prepend=dq[:1]) / DT
    inputs = make_inputs(q, dq, ddq if input_set == "extended" else None)
    current = torque_model.predict_current(inputs) + rng.normal(0, 0.05, q.shape)
    on = rng.integers(100, 400, shape)
    ticks = np.arange(n).reshape((n,) + (1,) * len(shape))
    current += ((ticks >= on) & (ticks < on + 150))[..., None] * rng.normal(0, 2.0, shape + (2,))
    current[rng.random((n,) + shape) < 0.03] = np.nan
    current[rng.random((n,) + shape + (2,)) < 0.01] = np.inf
    q[rng.random((n,) + shape) < 0.01] = np.nan
    dq[rng.random((n,) + shape + (2,)) < 0.01] = -np.inf
    restart_ticks = {250: None, 500: rng.random(shape) < 0.5}
    out = {}
    for backend in BACKENDS:
        est = ImpactEstimator(torque_model, QUIET, shape, mode=mode, backend=backend)
        q0 = np.nan_to_num(q[0], nan=0.5, posinf=0.5, neginf=0.5)
        dq0 = np.nan_to_num(dq[0], nan=0.0, posinf=0.0, neginf=0.0)
        est.reset(q0, dq0)
        results = []
        for k in range(1, n):
            if k in restart_ticks:
                est.reset(np.nan_to_num(q[k - 1], nan=0.5), np.nan_to_num(dq[k - 1], neginf=0.0),
                          restart_ticks[k])
            results.append(est.step(q[k], dq[k], current[k]))
        out[backend] = results
    reference, fused = out["numpy"], out["numba"]
    assert stack(reference, "detected").any() and not stack(reference, "detected").all()
    assert not stack(reference, "measurement_used").all()
    for name in FLOAT_FIELDS:
        np.testing.assert_allclose(stack(fused, name), stack(reference, name), rtol=1e-10,
                                   atol=1e-12, err_msg=name)
    for name in BOOL_FIELDS:
        np.testing.assert_array_equal(stack(fused, name), stack(reference, name), err_msg=name)
    assert fused[0].force.shape == shape + (2,) and fused[0].covariance.shape == shape + (2, 2)


def test_compiled_tanh_matches_numpy() -> None:
    """The numba backend's tanh (its own exp, so that it vectorises) is numpy's to 3.4e-16."""
    from estimator.kernels import _tanh_inplace

    z = np.concatenate([np.linspace(-30.0, 30.0, 20001), [0.0, -0.0, 1e-300, 19.9, 20.1, -700.0,
                                                          700.0, 1e300, -1e300]])
    got = z.copy()
    _tanh_inplace(got, np.empty(z.size, np.int64))
    np.testing.assert_allclose(got, np.tanh(z), rtol=0, atol=3.4e-16)
    assert np.all(np.abs(got) <= 1.0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mode", ["continuous", "swing"])
def test_run_over_a_block_equals_stepping(backend, mode) -> None:
    torque_model = random_model("extended", seed=4)
    rng = np.random.default_rng(11)
    q, dq = swing(rng, 400, (2, 4))
    current = torque_model.predict_current(make_inputs(q, dq, np.zeros_like(q)))
    current[150:300] += rng.normal(0, 2.0, (2, 4, 2))
    current[rng.random(current.shape[:-1]) < 0.03] = np.nan
    stepped = ImpactEstimator(torque_model, QUIET, (2, 4), mode=mode, backend=backend)
    blocked = ImpactEstimator(torque_model, QUIET, (2, 4), mode=mode, backend=backend)
    for est in (stepped, blocked):
        est.reset(q[0], dq[0])
    reference = [stepped.step(*tick) for tick in zip(q[1:], dq[1:], current[1:], strict=True)]
    blocks = [blocked.run(q[a:b], dq[a:b], current[a:b]) for a, b in ((1, 26), (26, 400))]
    assert blocks[0].force.shape == (25, 2, 4, 2)
    joined = ImpactResult.concatenate(blocks)
    for name in FLOAT_FIELDS + BOOL_FIELDS:
        np.testing.assert_allclose(getattr(joined, name), stack(reference, name),
                                   rtol=1e-12, atol=1e-12, err_msg=name)
    assert stack(reference, "detected").any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_run_rejects_bad_blocks_and_leaves_the_state(backend) -> None:
    est = ImpactEstimator(random_model(), QUIET, (4,), backend=backend)
    untouched = ImpactEstimator(random_model(), QUIET, (4,), backend=backend)
    q, dq = swing(np.random.default_rng(12), 30, (4,))
    est.reset(q[0], dq[0])
    untouched.reset(q[0], dq[0])
    with pytest.raises(ValueError, match=r"shape \(ticks,\) \+ \(4, 2\)"):
        est.run(q[1], dq[1], dq[1])
    degrees = np.degrees(q[1:])
    with pytest.raises(ValueError, match="expected rad"):
        est.run(degrees, dq[1:], np.zeros_like(dq[1:]))
    after, expected = (e.step(q[1], dq[1], np.ones((4, 2))) for e in (est, untouched))
    np.testing.assert_array_equal(after.filtered_torque, expected.filtered_torque)
    np.testing.assert_array_equal(after.covariance, expected.covariance)


def test_numba_backend_torque_measurement() -> None:
    rng = np.random.default_rng(10)
    q, dq = swing(rng, 300, (4,))
    current = exact_current(random_model(), q, dq) + rng.normal(0, 0.5, q.shape)
    a = run(ImpactEstimator(random_model(), QUIET, (4,), backend="numba"), q, dq, current)
    b = run(ImpactEstimator(random_model(), QUIET, (4,), backend="numpy", measurement="torque"),
            q, dq, current * TORQUE_PER_AMP)
    for name in FLOAT_FIELDS:
        np.testing.assert_allclose(stack(a, name), stack(b, name), rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- shipped models


def test_from_pretrained_paper() -> None:
    est = ImpactEstimator.from_pretrained(preset="paper", model="paper")
    assert est.params == paper_params()
    assert est.model.input_names == INPUT_SETS["paper"] and not est.uses_acceleration
    assert est.batch_shape == (4,)
    q, dq = swing(np.random.default_rng(6), 200, (4,))
    current = exact_current(est.model, q, dq)
    results = run(est, q, dq, current)
    assert not stack(results, "detected").any()
    assert_no_nan(results)


@pytest.mark.parametrize("name", ["paper", "extended"])
def test_from_pretrained_calibrated(name: str) -> None:
    est = ImpactEstimator.from_pretrained(preset="calibrated", model=name, batch_shape=(2, 4))
    assert est.params == load_calibration(calibration_path(name))
    assert est.uses_acceleration == (name == "extended")
    assert est.batch_shape == (2, 4)
    q, dq = swing(np.random.default_rng(7), 50, (2, 4))
    results = run(est, q, dq, np.zeros_like(q))
    assert_no_nan(results)
    assert dataclasses.is_dataclass(results[0])
    # Zero current is a valid reading of 0 N*m: every tick fuses it, and the outputs are the
    # paper's equations evaluated by hand (``reference_tick``).
    expected = reference_run(est, q, dq, np.zeros_like(q))
    for field in FLOAT_FIELDS + BOOL_FIELDS:
        np.testing.assert_allclose(stack(results, field), expected[field], rtol=1e-12,
                                   atol=1e-12, err_msg=field)
    np.testing.assert_array_equal(stack(results, "measured_torque"), 0.0)
    assert stack(results, "measurement_used").all() and stack(results, "active").all()
    gap = stack(results, "filtered_torque") - stack(results, "predicted_torque")
    assert np.abs(gap).max() > 0.01  # the zero reading really moves the filter


def reference_run(est: ImpactEstimator, q, dq, measured) -> dict[str, np.ndarray]:
    """Eq. 1-10 for a continuous-mode ``est``, per leg and joint in plain Python, from a reset
    at tick 0: the known answers for ticks 1.. (missing readings run the prediction only)."""
    n_ticks = q.shape[0]
    flat = [a.reshape(n_ticks, -1, 2) for a in (q, dq, measured)]
    ddq = np.diff(flat[1], axis=0, prepend=flat[1][:1]) / est.dt
    ddq[0] = 0.0  # the reset's start state has no acceleration
    inputs = (flat[0], flat[1], ddq) if est.uses_acceleration else flat[:2]
    tp = est.model.predict_torque(np.concatenate(inputs, axis=-1))
    scale = est.model.torque_per_amp if est.measurement == "current" else 1.0
    var_p, var_m = np.square(est.params.sigma_process), np.square(est.params.sigma_measurement)
    links = (est.geometry.link1, est.geometry.link2)
    legs = flat[0].shape[1]
    out = {f: np.zeros((n_ticks - 1, legs, 2)) for f in
           ("force", "intensity", "predicted_torque", "filtered_torque", "measured_torque")}
    out["covariance"] = np.zeros((n_ticks - 1, legs, 2, 2))
    for leg in range(legs):
        x, var = tp[0, leg].copy(), var_p.copy()
        for k in range(1, n_ticks):
            excess = np.zeros(2)
            for j in range(2):
                z = flat[2][k, leg, j] * scale
                x[j] += tp[k, leg, j] - tp[k - 1, leg, j]
                var[j] += var_p[j]
                if np.isfinite(z):
                    gain = var[j] / (var[j] + var_m[j])
                    x[j] += gain * (z - x[j])
                    var[j] *= 1.0 - gain
                gap = x[j] - tp[k, leg, j]
                excess[j] = np.sign(gap) * max(0.0, abs(gap) - est.params.threshold[j])
                out["intensity"][k - 1, leg, j] = abs(excess[j]) / links[j]
                out["measured_torque"][k - 1, leg, j] = z if np.isfinite(z) else np.nan
                out["covariance"][k - 1, leg, j, j] = var[j]
            jac = jacobian(flat[0][k, leg], est.geometry)
            out["force"][k - 1, leg] = -np.linalg.solve(jac.T, excess)
            out["predicted_torque"][k - 1, leg] = tp[k, leg]
            out["filtered_torque"][k - 1, leg] = x
    lead = (n_ticks - 1,) + est.batch_shape
    out = {name: a.reshape(lead + a.shape[2:]) for name, a in out.items()}
    out["force_magnitude"] = np.linalg.norm(out["force"], axis=-1)
    out["detected"] = np.any(out["intensity"] > 0, axis=-1)
    out["measurement_used"] = np.all(np.isfinite(out["measured_torque"]), axis=-1)
    out["active"] = np.ones(lead, bool)
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_and_missing_readings_have_known_outputs(model, backend) -> None:
    """Zero input: a static leg with T_m = T_p feels no force, and C_p follows the Riccati
    recursion. A NaN reading is a missing measurement: that joint runs the prediction only
    (T_f' = T_f + dT_p, C_p' = C_p + N_p), reports T_m NaN and measurement_used False, and the
    other joint fuses its reading; NaN encoders hold the last pose and T_p."""
    q = np.broadcast_to(static_pose(), (60, 4, 2)).copy()
    dq = np.zeros_like(q)
    current = exact_current(model, q, dq)
    gappy = current.copy()
    gappy[30, 1, 0] = np.nan  # hip reading of leg 1 missing
    gappy[31, 2] = np.inf  # both readings of leg 2 bad
    q_bad = q.copy()
    q_bad[32, 3, 1] = np.nan  # an encoder dropout on leg 3
    est = ImpactEstimator(model, QUIET, (4,), backend=backend)
    results = run(est, q_bad, dq, gappy)
    # Everywhere the data are good the answer is the hand-evaluated filter.
    expected = reference_run(est, q, dq, gappy)
    for field in FLOAT_FIELDS:
        got, want = stack(results, field), expected[field]
        np.testing.assert_allclose(got[:31], want[:31], rtol=1e-12, atol=1e-12, err_msg=field)
    # Zero input (T_m = T_p on a static leg): no force, no detection, T_f = T_p.
    np.testing.assert_array_equal(stack(results, "force"), 0.0)
    np.testing.assert_array_equal(stack(results, "intensity"), 0.0)
    assert not stack(results, "detected").any()
    tp = stack(results, "predicted_torque")
    np.testing.assert_allclose(stack(results, "filtered_torque"), tp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tp, np.broadcast_to(tp[0], tp.shape), rtol=0, atol=1e-15)
    var_p, var_m = np.square(QUIET.sigma_process), np.square(QUIET.sigma_measurement)
    var = stack(results, "covariance")[..., [0, 1], [0, 1]]  # (ticks, legs, joints)
    np.testing.assert_array_equal(stack(results, "covariance")[..., 0, 1], 0.0)
    prior = var[28] + var_p  # tick 29 -> 30 (results index k is tick k + 1)
    # Leg 1's hip: prediction only; its knee fuses the reading.
    assert var[29, 1, 0] == prior[1, 0]
    assert var[29, 1, 1] == pytest.approx(prior[1, 1] * var_m[1] / (prior[1, 1] + var_m[1]),
                                          rel=1e-12)
    r30 = results[29]
    assert np.isnan(r30.measured_torque[1, 0]) and np.isfinite(r30.measured_torque[1, 1])
    np.testing.assert_array_equal(r30.measurement_used, [True, False, True, True])
    # Leg 2: no reading at all at tick 31.
    r31 = results[30]
    assert np.all(np.isnan(r31.measured_torque[2])) and not r31.measurement_used[2]
    np.testing.assert_array_equal(var[30, 2], var[29, 2] + var_p)
    np.testing.assert_array_equal(r31.filtered_torque[2], results[29].filtered_torque[2])
    # Leg 3: the encoder dropout holds T_p and the pose; nothing is fused on that leg.
    r32 = results[31]
    np.testing.assert_array_equal(r32.predicted_torque[3], results[30].predicted_torque[3])
    np.testing.assert_array_equal(r32.filtered_torque[3], results[30].filtered_torque[3])
    assert np.all(np.isnan(r32.measured_torque[3])) and not r32.measurement_used[3]
    np.testing.assert_array_equal(var[31, 3], var[30, 3] + var_p)
    assert r32.active.all() and not r32.detected.any()
    np.testing.assert_array_equal(r32.force, 0.0)


def test_tick_outputs_follow_the_result_fields() -> None:
    assert TickOutputs._fields == tuple(f.name for f in dataclasses.fields(ImpactResult))


def test_from_pretrained_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match="preset"):
        ImpactEstimator.from_pretrained(preset="table1", model="paper")
    with pytest.raises(FileNotFoundError, match="shipped"):
        ImpactEstimator.from_pretrained(preset="paper", model="nope")


def test_each_rate_has_its_shipped_calibration() -> None:
    """The filter's noise levels and thresholds are per tick: the estimator takes the
    calibration of its rate (1 / dt), and warns when none ships at that rate."""
    from estimator.pipeline import (
        CalibrationRateWarning,
        calibration_path,
        shipped_calibration_rates,
    )

    for model in ("body", "extended", "paper"):
        assert shipped_calibration_rates(model) == [500.0, 1000.0]
        for rate in (500.0, 1000.0):
            path = calibration_path(model, rate)
            assert path.name == f"{model}.calibration.{rate:g}hz.json"
            # The 1 kHz files predate the field; the 500 Hz ones record it.
            assert json.loads(path.read_text()).get("control_rate_hz") in (rate, None)
    est = ImpactEstimator.from_pretrained(dt=2e-3)
    assert est.params == load_calibration(calibration_path("body", 500.0))
    assert est.params != ImpactEstimator.from_pretrained(dt=1e-3).params
    with pytest.warns(CalibrationRateWarning, match="none at 800 Hz"):
        assert calibration_path("body", 800.0) == calibration_path("body", 1000.0)
    with pytest.raises(FileNotFoundError, match="no shipped calibration"):
        calibration_path("nope")
