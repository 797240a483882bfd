"""The paper's torque UKF (Huynh & Bae, Sec. IV.A, eq. 1-8), reference and closed form.

State T_f in R^2 (hip, knee torque, N*m) per leg. Transition and measurement (eq. 4, 5):

    g(chi) = chi + diff(T_f, T_p) + v_p,      h(chi) = chi + v_m

``diff`` is read as the ANN's change along the trajectory, u[k] = T_p[k] - T_p[k-1]
(reading A of the paper's diff; docs/estimator.md). Then the filter error e = T_f - T_p obeys
e[k] = (1 - K) e[k-1] + K (T_m[k] - T_p[k]): an exponentially weighted average of the raw
residual, which is what lets a contact build up above the noise. Reading B
(diff = T_p - chi) would make the prediction T_p itself and T_f - T_p = K (T_m - T_p), a
scaled copy of the raw residual with no smoothing at all, so it is not used.

The noise terms v_p, v_m enter as the covariances N_p, N_m (their mean, zero, is what the
mean propagates); the paper's bounds [-3.4, 3.4] N*cm are kept in the preset for reference.

g and h are affine, so the unscented transform is exact and the UKF equals a linear Kalman
filter with F = H = I and input u, whatever alpha, beta, kappa. That closed form is written
once, per joint, in ``estimator.tick`` (``kalman_predict``, ``kalman_update``: what
``ImpactEstimator`` runs); ``KalmanTorqueFilter`` applies it batched over any leading shape
(envs, legs), and ``reference_ukf`` builds the filterpy UKF the tests hold it equal to.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba import guvectorize

from estimator.tick import kalman_predict, kalman_update, refresh_cache_of

refresh_cache_of(__file__)


N_CM = 0.01  # N*m per N*cm: the paper's Table I is in N*cm


@dataclass(frozen=True)
class FilterParams:
    """UKF parameters (SI). Per-joint arrays are (hip, knee).

    Attributes:
        sigma_process: sigma_p, std of the process noise per tick, N*m (N_p = diag(sigma_p^2)).
        sigma_measurement: sigma_m, std of the measured torque, N*m (N_m = diag(sigma_m^2)).
        threshold: T_threshold of eq. 9, N*m (at rest, with ``threshold_slopes``).
        threshold_slopes: None for the paper's fixed threshold, or per joint (hip, knee) the
            slopes of a state-dependent one, T_thr = threshold + sum_m slope_m |x_m - x0_m|
            over the torque model's inputs after the angles (|dq|, |ddq|, the IMU features'
            departure from rest; ``estimator.calibrate``), N*m per input unit.
        alpha, beta, kappa: Merwe sigma-point parameters (lambda = alpha^2 (d + kappa) - d).
        process_bound, measurement_bound: the paper's v_p, v_m ranges, N*m (documentation).
    """

    sigma_process: tuple[float, float]
    sigma_measurement: tuple[float, float]
    threshold: tuple[float, float]
    alpha: float = 10.0
    beta: float = 2.0
    kappa: float = 0.0
    process_bound: float | None = None
    measurement_bound: float | None = None
    threshold_slopes: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if self.threshold_slopes is not None:
            try:
                slopes = np.asarray(self.threshold_slopes, dtype=float)
            except (TypeError, ValueError):
                slopes = np.full(0, np.nan)
            if slopes.ndim != 2 or slopes.shape[0] != 2 or not np.all(np.isfinite(slopes)) \
                    or np.any(slopes < 0):
                raise ValueError(
                    f"FilterParams.threshold_slopes must be (hip, knee) rows of finite values "
                    f">= 0, got {self.threshold_slopes}")
            object.__setattr__(self, "threshold_slopes",
                               tuple(tuple(float(v) for v in row) for row in slopes))
        for name in ("sigma_process", "sigma_measurement", "threshold"):
            try:
                value = np.asarray(getattr(self, name), dtype=float)
            except (TypeError, ValueError):
                value = np.full(0, np.nan)  # ragged or non-numeric: reported below
            if value.shape != (2,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(
                    f"FilterParams.{name} must be two finite values >= 0 (hip, knee) in N*m, "
                    f"got {getattr(self, name)}"
                )
        if np.any(np.asarray(self.sigma_measurement) == 0):
            raise ValueError("FilterParams.sigma_measurement must be > 0")
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise ValueError(f"FilterParams.alpha must be finite and > 0, got {self.alpha}")
        if not (np.isfinite(self.beta) and np.isfinite(self.kappa) and 2 + self.kappa > 0):
            raise ValueError(
                f"FilterParams.beta, kappa must be finite with 2 + kappa > 0 (sigma points of "
                f"a 2-D state), got beta={self.beta}, kappa={self.kappa}"
            )

    @property
    def process_cov(self) -> np.ndarray:
        return np.diag(np.square(self.sigma_process))

    @property
    def measurement_cov(self) -> np.ndarray:
        return np.diag(np.square(self.sigma_measurement))

    def to_dict(self) -> dict:
        return asdict(self)


def paper_params() -> FilterParams:
    """Table I of the paper, converted from N*cm to N*m."""
    return FilterParams(
        sigma_process=(8.5 * N_CM, 8.5 * N_CM),
        sigma_measurement=(178.0 * N_CM, 178.0 * N_CM),
        threshold=(1.0 * N_CM, 1.0 * N_CM),
        alpha=10.0,
        beta=2.0,
        kappa=0.0,
        process_bound=3.4 * N_CM,
        measurement_bound=3.4 * N_CM,
    )


class KalmanTorqueFilter:
    """The UKF in closed form, batched over any leading shape: state (..., 2) N*m.

    N_p and N_m are diagonal and C_p starts at N_p, so the covariance stays diagonal and each
    joint is an independent scalar Kalman filter; ``variance`` (..., 2) holds the diagonal
    and ``covariance`` (..., 2, 2) the full matrix.

    ``predict(u)`` adds the ANN's torque change u (..., 2) N*m and N_p; ``update(z, valid)``
    fuses the measured torque z (..., 2) N*m where ``valid`` ((...) per leg or (..., 2) per
    joint) is True and keeps the prediction elsewhere, so a missing or non-finite sample
    never reaches the state.
    """

    def __init__(self, params: FilterParams, batch_shape: tuple[int, ...] = ()) -> None:
        self.params = params
        self.batch_shape = tuple(batch_shape)
        self._q = np.square(np.asarray(params.sigma_process, dtype=float))
        self._r = np.square(np.asarray(params.sigma_measurement, dtype=float))
        self.x = np.zeros(self.batch_shape + (2,))
        self.variance = np.broadcast_to(self._q, self.x.shape).copy()

    def reset(self, x0: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Start at x0 (..., 2) with covariance N_p (the paper's C_p = N_p at the start point).

        With ``mask`` (...) only those entries restart.
        """
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), self.x.shape)
        if mask is None:
            self.x = x0.copy()
            self.variance = np.broadcast_to(self._q, self.x.shape).copy()
        else:
            keep = ~np.asarray(mask, dtype=bool)[..., None]
            self.x = np.where(keep, self.x, x0)
            self.variance = np.where(keep, self.variance, self._q)

    def predict(self, u: np.ndarray, mask: np.ndarray | None = None) -> None:
        """x' = x + u, C_p' = C_p + N_p (eq. 3 with g affine); only where ``mask`` (...)."""
        on = True if mask is None else np.asarray(mask, dtype=bool)[..., None]
        self.x, self.variance = _predict(self.x, self.variance, np.asarray(u, dtype=float),
                                         self._q, on)

    def update(self, z: np.ndarray, valid: np.ndarray | None = None) -> None:
        """K = C_p' / (C_p' + N_m), x = x' + K (z - x'), C_p = (1 - K) C_p' (eq. 6-8)."""
        if valid is None:
            valid = True
        else:
            valid = np.asarray(valid, dtype=bool)
            if valid.shape != self.x.shape:  # per leg (...) rather than per joint (..., 2)
                valid = valid[..., None]
        self.x, self.variance = _update(self.x, self.variance, np.asarray(z, dtype=float),
                                        self._r, valid)

    @property
    def covariance(self) -> np.ndarray:
        """C_p as matrices, (..., 2, 2) (N*m)^2."""
        cov = np.zeros(self.x.shape + (2,))
        cov[..., 0, 0] = self.variance[..., 0]
        cov[..., 1, 1] = self.variance[..., 1]
        return cov

    @property
    def gain_steady_state(self) -> np.ndarray:
        """Per-joint steady-state Kalman gain K, (2,), dimensionless."""
        q, r = self._q, self._r
        prior = (q + np.sqrt(q**2 + 4 * q * r)) / 2
        return prior / (prior + r)


# The filter update as numpy ufuncs of ``estimator.tick``'s scalar functions (written once).
# No cache=True: numba's gufunc cache is two files, and two processes compiling at
# once can leave them inconsistent, after which every load segfaults (numba issue
# 10128; seen here with two test workers). Compiling at import costs ~0.1 s.
@guvectorize(["void(f8, f8, f8, f8, b1, f8[:], f8[:])"], "(),(),(),(),()->(),()")
def _predict(x, variance, u, process_var, on, x_out, variance_out):
    x_out[0], variance_out[0] = x, variance
    if on:
        x_out[0], variance_out[0] = kalman_predict(x, variance, u, process_var)


# No cache=True (see _predict).
@guvectorize(["void(f8, f8, f8, f8, b1, f8[:], f8[:])"], "(),(),(),(),()->(),()")
def _update(x, variance, z, measurement_var, valid, x_out, variance_out):
    x_out[0], variance_out[0] = x, variance
    if valid:
        x_out[0], variance_out[0] = kalman_update(x, variance, z, measurement_var)


def reference_ukf(params: FilterParams, x0: np.ndarray):
    """The filterpy UKF of eq. 1-8 for one leg, with u passed to ``predict(u=...)``.

    Only the reference for tests and the naive benchmark; the production path is
    ``KalmanTorqueFilter``.
    """
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    points = MerweScaledSigmaPoints(n=2, alpha=params.alpha, beta=params.beta, kappa=params.kappa)

    def fx(chi, dt, u=None):
        return chi if u is None else chi + u

    def hx(chi):
        return chi

    ukf = UnscentedKalmanFilter(dim_x=2, dim_z=2, dt=1.0, hx=hx, fx=fx, points=points)
    ukf.x = np.asarray(x0, dtype=float).copy()
    ukf.P = params.process_cov.copy()
    ukf.Q = params.process_cov.copy()
    ukf.R = params.measurement_cov.copy()
    return ukf
