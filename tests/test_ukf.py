"""The torque UKF: the closed form equals filterpy's UKF, steady-state gain, masks, robustness.

The reference is filterpy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` built by
``estimator.ukf.reference_ukf``; the production path is the batched ``KalmanTorqueFilter``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.ukf import FilterParams, KalmanTorqueFilter, paper_params, reference_ukf

TOL = 1e-9
N_STEPS = 2500


def smooth_torque(rng: np.random.Generator, n: int, shape: tuple[int, ...] = ()) -> np.ndarray:
    """A random smooth no-load torque series T_p, (n, *shape, 2) N*m: sines plus a slow walk."""
    t = np.arange(n)[(slice(None),) + (None,) * (len(shape) + 1)] * 1e-3
    out = np.zeros((n, *shape, 2))
    for _ in range(3):
        amp = rng.uniform(0.1, 2.0, shape + (2,))
        freq = rng.uniform(0.5, 5.0, shape + (2,))
        phase = rng.uniform(0, 2 * np.pi, shape + (2,))
        out += amp * np.sin(2 * np.pi * freq * t + phase)
    walk = np.cumsum(rng.normal(0.0, 2e-3, out.shape), axis=0)
    return out + walk


def random_params(rng: np.random.Generator, alpha: float) -> FilterParams:
    """Independent per-joint sigma levels spread over 1e-3..3 N*m (log-uniform)."""
    return FilterParams(
        sigma_process=tuple(10.0 ** rng.uniform(-3, 0.5, 2)),
        sigma_measurement=tuple(10.0 ** rng.uniform(-3, 0.5, 2)),
        threshold=(0.01, 0.01),
        alpha=alpha,
    )


def run_reference(params, tp, z, valid=None):
    """filterpy over one leg's series: states (n, 2) and covariances (n, 2, 2) after each tick."""
    ukf = reference_ukf(params, tp[0])
    xs, ps = [ukf.x.copy()], [ukf.P.copy()]
    for k in range(1, tp.shape[0]):
        ukf.predict(u=tp[k] - tp[k - 1])
        if valid is None or valid[k]:
            ukf.update(z[k])
        xs.append(ukf.x.copy())
        ps.append(ukf.P.copy())
    return np.array(xs), np.array(ps)


def run_closed_form(params, tp, z, valid=None):
    """KalmanTorqueFilter over (n, *batch, 2): states and full covariances after each tick."""
    kf = KalmanTorqueFilter(params, batch_shape=tp.shape[1:-1])
    kf.reset(tp[0])
    xs, ps = [kf.x.copy()], [kf.covariance]
    for k in range(1, tp.shape[0]):
        kf.predict(tp[k] - tp[k - 1])
        kf.update(z[k], None if valid is None else valid[k])
        xs.append(kf.x.copy())
        ps.append(kf.covariance)
    return np.array(xs), np.array(ps)


# --------------------------------------------------------------------------- filterpy equality


@pytest.mark.parametrize("alpha", [0.5, 1.0, 3.0, 10.0])
@pytest.mark.parametrize("levels", ["paper", "random"])
def test_closed_form_equals_filterpy_single_leg(alpha: float, levels: str) -> None:
    rng = np.random.default_rng(1000 + int(alpha * 10) + (levels == "random"))
    if levels == "paper":
        params = dataclasses.replace(paper_params(), alpha=alpha)
    else:
        params = random_params(rng, alpha)
    tp = smooth_torque(rng, N_STEPS)
    z = tp + rng.normal(0.0, 1.0, tp.shape) * np.asarray(params.sigma_measurement)
    z[N_STEPS // 2 :] += rng.normal(0.0, 3.0, 2)  # a contact-like offset halfway through
    x_ref, p_ref = run_reference(params, tp, z)
    x, p = run_closed_form(params, tp, z)
    assert x.shape == (N_STEPS, 2) and p.shape == (N_STEPS, 2, 2)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=TOL)
    # The filter did something: it is neither the prediction nor the raw measurement.
    assert not np.allclose(x, tp, atol=1e-6) and not np.allclose(x, z, atol=1e-6)


@pytest.mark.parametrize("alpha", [1.0, 10.0])
def test_closed_form_batch_equals_separate_filterpy_legs(alpha: float) -> None:
    """A (3, 4) batch, each leg with its own series and dropped samples, vs 12 filterpy UKFs."""
    rng = np.random.default_rng(2024 + int(alpha))
    params = dataclasses.replace(paper_params(), alpha=alpha)
    shape = (3, 4)
    n = 2000
    tp = smooth_torque(rng, n, shape)
    z = tp + rng.normal(0.0, 1.78, tp.shape) + rng.normal(0.0, 1.0, shape + (2,))
    valid = rng.random((n,) + shape) > 0.1
    z[~valid] = np.where(rng.random(((~valid).sum(), 2)) < 0.5, np.nan, np.inf)
    x, p = run_closed_form(params, tp, z, valid)
    assert x.shape == (n, 3, 4, 2) and p.shape == (n, 3, 4, 2, 2)
    for i in range(3):
        for j in range(4):
            x_ref, p_ref = run_reference(params, tp[:, i, j], z[:, i, j], valid[:, i, j])
            np.testing.assert_allclose(x[:, i, j], x_ref, rtol=0, atol=TOL)
            np.testing.assert_allclose(p[:, i, j], p_ref, rtol=0, atol=TOL)


# --------------------------------------------------------------------------- steady state


def test_paper_steady_state_gain() -> None:
    params = paper_params()
    kf = KalmanTorqueFilter(params)
    predicted = kf.gain_steady_state
    assert predicted.shape == (2,)
    np.testing.assert_allclose(predicted, [0.0466, 0.0466], atol=5e-4)
    r = np.square(params.sigma_measurement)
    rng = np.random.default_rng(3)
    gains = []
    for _ in range(3000):
        kf.predict(rng.normal(0, 0.01, 2))
        prior = kf.variance.copy()
        gains.append(prior / (prior + r))
        kf.update(rng.normal(0, 1.78, 2))
        # The update applied exactly that gain to the variance.
        np.testing.assert_allclose(kf.variance, (1 - gains[-1]) * prior, rtol=1e-12)
    gains = np.array(gains)
    np.testing.assert_allclose(gains[-1], predicted, rtol=1e-9)
    assert abs(gains[0, 0] - predicted[0]) > 1e-2  # it started far from the steady state
    # filterpy converges to the same gain matrix.
    ukf = reference_ukf(params, np.zeros(2))
    for _ in range(1000):
        ukf.predict(u=np.zeros(2))
        ukf.update(rng.normal(0, 1.78, 2))
    np.testing.assert_allclose(ukf.K, np.diag(predicted), atol=1e-9)


def test_steady_state_gain_random_levels() -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        params = random_params(rng, alpha=10.0)
        kf = KalmanTorqueFilter(params)
        for _ in range(20000):
            kf.predict(0.0)
            prior = kf.variance.copy()
            kf.update(np.zeros(2))
        gain = prior / (prior + np.square(params.sigma_measurement))
        np.testing.assert_allclose(kf.gain_steady_state, gain, rtol=1e-6)


# --------------------------------------------------------------------------- masks


def test_masked_update_keeps_prediction() -> None:
    rng = np.random.default_rng(5)
    params = random_params(rng, alpha=10.0)
    q = np.square(params.sigma_process)
    kf = KalmanTorqueFilter(params, batch_shape=(6,))
    kf.reset(rng.normal(0, 1, (6, 2)))
    for _ in range(10):
        kf.predict(rng.normal(0, 0.1, (6, 2)))
        kf.update(rng.normal(0, 1, (6, 2)))
    x0, var0 = kf.x.copy(), kf.variance.copy()
    u = rng.normal(0, 0.1, (6, 2))
    z = rng.normal(0, 1, (6, 2))
    valid = np.array([True, False, True, False, False, True])
    z[1] = np.nan
    z[3] = [np.inf, -np.inf]
    kf.predict(u)
    kf.update(z, valid)
    # Prediction only where invalid: x' = x + u, C' = C + N_p.
    np.testing.assert_array_equal(kf.x[~valid], (x0 + u)[~valid])
    np.testing.assert_array_equal(kf.variance[~valid], (var0 + q)[~valid])
    # A full Kalman step where valid.
    prior = var0 + q
    gain = prior / (prior + np.square(params.sigma_measurement))
    expected_x = x0 + u + gain * (z - x0 - u)
    np.testing.assert_allclose(kf.x[valid], expected_x[valid], rtol=1e-12)
    np.testing.assert_allclose(kf.variance[valid], ((1 - gain) * prior)[valid], rtol=1e-12)
    assert np.all(np.isfinite(kf.x)) and np.all(np.isfinite(kf.variance))
    # All-valid mask equals no mask.
    a = KalmanTorqueFilter(params, (6,))
    b = KalmanTorqueFilter(params, (6,))
    zz = rng.normal(0, 1, (6, 2))
    a.update(zz, np.ones(6, bool))
    b.update(zz)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.variance, b.variance)


def test_reset_with_mask_restarts_only_masked_entries() -> None:
    rng = np.random.default_rng(6)
    params = paper_params()
    q = np.square(params.sigma_process)
    kf = KalmanTorqueFilter(params, batch_shape=(2, 3))
    assert kf.x.shape == (2, 3, 2) and kf.covariance.shape == (2, 3, 2, 2)
    for _ in range(50):
        kf.predict(rng.normal(0, 0.1, (2, 3, 2)))
        kf.update(rng.normal(0, 2, (2, 3, 2)))
    x_before, var_before = kf.x.copy(), kf.variance.copy()
    assert not np.allclose(var_before, q)
    mask = np.array([[True, False, False], [False, True, True]])
    x0 = rng.normal(0, 1, (2, 3, 2))
    kf.reset(x0, mask)
    np.testing.assert_array_equal(kf.x[mask], x0[mask])
    np.testing.assert_array_equal(kf.variance[mask], np.broadcast_to(q, (3, 2)))
    np.testing.assert_array_equal(kf.x[~mask], x_before[~mask])
    np.testing.assert_array_equal(kf.variance[~mask], var_before[~mask])
    # Without a mask everything restarts; a (2,) start broadcasts over the batch.
    kf.reset(np.array([0.5, -0.5]))
    np.testing.assert_array_equal(kf.x, np.broadcast_to([0.5, -0.5], (2, 3, 2)))
    np.testing.assert_array_equal(kf.variance, np.broadcast_to(q, (2, 3, 2)))


def test_single_leg_batch_shape() -> None:
    kf = KalmanTorqueFilter(paper_params())
    assert kf.x.shape == (2,) and kf.variance.shape == (2,) and kf.covariance.shape == (2, 2)
    kf.reset(np.array([1.0, 2.0]))
    kf.predict(np.array([0.1, 0.1]))
    kf.update(np.array([np.nan, 0.0]), valid=np.bool_(False))
    np.testing.assert_allclose(kf.x, [1.1, 2.1], rtol=1e-15)


# --------------------------------------------------------------------------- property test

BATCH = 1000
STEPS = 2000


@settings(max_examples=10, deadline=None, derandomize=True)
@given(
    log_sigma_p=st.lists(st.floats(-4.0, 1.0), min_size=2, max_size=2),
    log_sigma_m=st.lists(st.floats(-4.0, 1.0), min_size=2, max_size=2),
    drop_rate=st.floats(0.0, 1.0),
    u_scale=st.floats(1e-6, 1e3),
    z_scale=st.floats(1e-6, 1e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_covariance_stays_spd_and_state_finite(
    log_sigma_p, log_sigma_m, drop_rate, u_scale, z_scale, seed
) -> None:
    """BATCH x STEPS leg-steps per example (2 M), NaN/inf in z wherever the mask drops it."""
    rng = np.random.default_rng(seed)
    params = FilterParams(
        sigma_process=tuple(10.0 ** np.array(log_sigma_p)),
        sigma_measurement=tuple(10.0 ** np.array(log_sigma_m)),
        threshold=(0.01, 0.01),
    )
    q = np.square(params.sigma_process)
    kf = KalmanTorqueFilter(params, batch_shape=(BATCH,))
    kf.reset(rng.normal(0, z_scale, (BATCH, 2)))
    bad = np.array([np.nan, np.inf, -np.inf])
    ever_valid = np.zeros(BATCH, bool)
    for k in range(STEPS):
        u = rng.normal(0, u_scale, (BATCH, 2))
        z = rng.normal(0, z_scale, (BATCH, 2))
        valid = rng.random(BATCH) >= drop_rate
        ever_valid |= valid
        z[~valid] = bad[rng.integers(0, 3, ((~valid).sum(), 2))]
        prior = kf.variance + q
        kf.predict(u)
        kf.update(z, valid)
        if k % 500 == 250:  # restart a random subset now and then
            kf.reset(rng.normal(0, z_scale, (BATCH, 2)), rng.random(BATCH) < 0.2)
        else:
            # Variance never grows past the prior, and only invalid legs keep the prior.
            assert np.all(kf.variance <= prior * (1 + 1e-12))
            np.testing.assert_array_equal(kf.variance[~valid], prior[~valid])
        assert np.all(np.isfinite(kf.x))
        assert np.all(np.isfinite(kf.variance)) and np.all(kf.variance > 0)
        if k % 100 == 0:
            cov = kf.covariance
            assert np.all(np.isfinite(cov))
            np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
            assert np.all(np.linalg.eigvalsh(cov) > 0)
    cov = kf.covariance
    np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
    np.linalg.cholesky(cov)  # raises LinAlgError unless positive definite
    # A leg that saw measurements has variance no larger than the always-predicting bound.
    assert np.all(kf.variance[ever_valid] <= q * (STEPS + 1) * (1 + 1e-9))


# --------------------------------------------------------------------------- parameters


def _params(**overrides) -> dict:
    base = {"sigma_process": (0.1, 0.1), "sigma_measurement": (1.0, 1.0),
            "threshold": (0.01, 0.01)}
    base.update(overrides)
    return base


@pytest.mark.parametrize("field", ["sigma_process", "sigma_measurement", "threshold"])
@pytest.mark.parametrize(
    "value",
    [(0.1,), (0.1, 0.2, 0.3), ((0.1, 0.2), (0.3, 0.4)), 0.1, (-0.1, 0.2), (0.1, -1e-12),
     (np.nan, 0.1), (0.1, np.inf), (-np.inf, 0.1), None],
    ids=["len1", "len3", "2x2", "scalar", "neg0", "neg1", "nan", "inf", "-inf", "none"],
)
def test_filter_params_rejects_bad_values_naming_the_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        FilterParams(**_params(**{field: value}))


@pytest.mark.parametrize("value", [((0.1, 0.2), 0.3), ("a", "b")], ids=["ragged", "text"])
def test_filter_params_rejects_unconvertible_values_naming_the_field(value) -> None:
    with pytest.raises(ValueError, match="sigma_process"):
        FilterParams(**_params(sigma_process=value))


def test_filter_params_rejects_zero_measurement_noise_and_bad_alpha() -> None:
    with pytest.raises(ValueError, match="sigma_measurement"):
        FilterParams(**_params(sigma_measurement=(1.0, 0.0)))
    for alpha in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="alpha"):
            FilterParams(**_params(), alpha=alpha)
    # Zero process noise and zero threshold are allowed.
    FilterParams(**_params(sigma_process=(0.0, 0.0), threshold=(0.0, 0.0)))


def test_paper_params_are_table_one_in_si() -> None:
    p = paper_params()
    assert p.sigma_process == pytest.approx((0.085, 0.085), rel=1e-12)
    assert p.sigma_measurement == pytest.approx((1.78, 1.78), rel=1e-12)
    assert p.threshold == pytest.approx((0.01, 0.01), rel=1e-12)
    assert (p.alpha, p.beta, p.kappa) == (10.0, 2.0, 0.0)
    assert p.process_bound == pytest.approx(0.034) and p.measurement_bound == pytest.approx(0.034)
    np.testing.assert_allclose(p.process_cov, np.diag([0.085**2] * 2), rtol=1e-12)
    np.testing.assert_allclose(p.measurement_cov, np.diag([1.78**2] * 2), rtol=1e-12)
    assert p.to_dict()["sigma_measurement"] == p.sigma_measurement
