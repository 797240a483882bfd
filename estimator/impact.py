"""Impact intensity from the torque gap (paper eq. 9-10), and the foot force it implies.

All functions are pure and batched over leading axes; the last axis is (hip, knee). They are
numpy ufuncs built from ``estimator.tick``'s scalar functions, the ones the estimator's tick
runs, so the mapping is written once.
"""

from __future__ import annotations

import numpy as np
from numba import guvectorize, vectorize

from estimator import tick
from estimator.kinematics import LegGeometry, jacobian

tick.refresh_cache_of(__file__)


@vectorize(["f8(f8, f8)"], cache=True)
def _dead_band(gap, threshold):
    return tick.dead_band(gap, threshold)


@vectorize(["f8(f8, f8)"], cache=True)
def _lever_arm(t_diff, link):
    return tick.lever_arm(t_diff, link)


# No cache=True: numba's gufunc cache is two files, and two processes compiling at
# once can leave them inconsistent, after which every load segfaults (numba issue
# 10128; seen here with two test workers). Compiling at import costs ~0.1 s.
@guvectorize(["void(f8[:], b1[:])"], "(j)->()")
def _any_impact(intensity, out):
    out[0] = False
    for j in range(intensity.shape[0]):
        if tick.is_impact(intensity[j]):
            out[0] = True


# No cache=True (see _any_impact).
@guvectorize(["void(f8[:], f8[:], f8, f8, f8, f8[:])"], "(j),(j),(),(),()->(j)")
def _foot_force(q, excess, link1, link2, min_abs_det, out):
    out[0], out[1] = tick.foot_force(q[0], q[1], excess[0], excess[1], link1, link2, min_abs_det)


def torque_excess(
    filtered: np.ndarray, predicted: np.ndarray, threshold: np.ndarray
) -> np.ndarray:
    """Signed dead-banded torque gap, (..., 2) N*m.

    sign(T_f - T_p) * max(0, |T_f - T_p| - T_thr); its absolute value is eq. 9's T_diff.
    """
    gap = np.asarray(filtered, dtype=float) - np.asarray(predicted, dtype=float)
    return _dead_band(gap, np.asarray(threshold, dtype=float))


def torque_diff(filtered: np.ndarray, predicted: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Eq. 9: T_diff = max(0, |T_f - T_p| - T_thr), (..., 2) N*m."""
    return np.abs(torque_excess(filtered, predicted, threshold))


def lever_arm_force(t_diff: np.ndarray, geometry: LegGeometry = LegGeometry()) -> np.ndarray:
    """Eq. 10, the paper's Gamma: F = (T_H / link1, T_K / link2), (..., 2) N.

    Each joint's torque excess over the link it drives (the paper's lever arms, link 1 and
    link 2). The two components are intensities per joint, not a force vector.
    """
    return _lever_arm(np.asarray(t_diff, dtype=float), np.array([geometry.link1, geometry.link2]))


def foot_force(
    q: np.ndarray, excess: np.ndarray, geometry: LegGeometry = LegGeometry(),
    min_abs_det: float = 1e-3,
) -> np.ndarray:
    """Contact force on the foot in the leg plane (x, z), (..., 2) N, from the torque excess.

    A static external force f on the foot needs joint torque -J^T f from the motors, so the
    motors' surplus dT = T_f - T_p maps to f = -J(q)^-T dT. Near the straight-leg singularity
    (|det J| < ``min_abs_det`` m^2) the force is not observable and 0 is returned.
    """
    q, excess = np.asarray(q, dtype=float), np.asarray(excess, dtype=float)
    for name, value in (("q", q), ("excess", excess)):
        if value.shape[-1:] != (2,):
            raise ValueError(f"{name} must have shape (..., 2) = (hip, knee); got {value.shape}")
    return _foot_force(q, excess, geometry.link1, geometry.link2, min_abs_det)


def collision_detected(force: np.ndarray) -> np.ndarray:
    """The paper's rule: a collision when any element of F (eq. 10) is > 0. Shape (...)."""
    return _any_impact(np.asarray(force, dtype=float))


def foot_force_std(
    q: np.ndarray, covariance: np.ndarray, geometry: LegGeometry = LegGeometry(),
    min_abs_det: float = 1e-3,
) -> np.ndarray:
    """Standard deviation of the foot force (x, z), (..., 2) N, implied by the filter's
    covariance of T_f, (..., 2, 2) (N*m)^2: cov f = J^-T C J^-1 (the map of ``foot_force``).

    Near the singularity (where ``foot_force`` reports 0) it is 0 too.
    """
    jac = jacobian(q, geometry)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    safe = np.abs(det) >= min_abs_det
    inv = np.linalg.inv(np.where(safe[..., None, None], jac, np.eye(2)))
    inv_t = np.swapaxes(inv, -1, -2)
    cov_f = inv_t @ np.asarray(covariance, dtype=float) @ inv
    std = np.sqrt(np.maximum(np.diagonal(cov_f, axis1=-2, axis2=-1), 0.0))
    return np.where(safe[..., None], std, 0.0)
