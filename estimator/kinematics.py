"""Planar kinematics of a 2-DoF leg (hip + knee about the lateral axis), vectorized over legs.

Conventions (match ``assets/urdf/quadruped.urdf``):

* Leg plane: x forward, z up, origin at the hip joint. Units: m, rad, rad/s.
* ``theta_hip = 0`` points link 1 straight down; ``theta_knee`` is the angle of link 2 relative
  to link 1. Positive angles rotate about +y, i.e. swing the link backwards (towards -x).
* Knee-bend convention: the knee works with ``theta_knee > 0`` (joint limits 0.05..2.8 rad), so
  the knee sits in front of the hip-foot line. ``inverse_kinematics`` returns that branch.

Every function takes arrays whose last axis holds (hip, knee) or (x, z); leading axes (legs,
environments, time) broadcast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LegGeometry:
    """Link lengths of one leg, in metres (hip axis to knee axis, knee axis to foot centre)."""

    link1: float = 0.25
    link2: float = 0.25

    def __post_init__(self) -> None:
        if not (self.link1 > 0 and self.link2 > 0):
            raise ValueError(f"link lengths must be positive, got {self.link1}, {self.link2}")


def _split(q: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (2,):
        raise ValueError(f"{name} must have shape (..., 2) = (hip, knee); got {q.shape}")
    return q[..., 0], q[..., 1]


def forward_kinematics(q: np.ndarray, geometry: LegGeometry = LegGeometry()) -> np.ndarray:
    """Foot position (x, z) in the hip frame, m. ``q``: (..., 2) joint angles, rad."""
    th, tk = _split(q, "q")
    l1, l2 = geometry.link1, geometry.link2
    x = -l1 * np.sin(th) - l2 * np.sin(th + tk)
    z = -l1 * np.cos(th) - l2 * np.cos(th + tk)
    return np.stack([x, z], axis=-1)


def knee_position(q: np.ndarray, geometry: LegGeometry = LegGeometry()) -> np.ndarray:
    """Knee axis position (x, z) in the hip frame, m. ``q``: (..., 2) joint angles, rad."""
    th, _ = _split(q, "q")
    return np.stack([-geometry.link1 * np.sin(th), -geometry.link1 * np.cos(th)], axis=-1)


def jacobian(q: np.ndarray, geometry: LegGeometry = LegGeometry()) -> np.ndarray:
    """Foot Jacobian d(x, z)/d(theta_hip, theta_knee), shape (..., 2, 2), m/rad."""
    th, tk = _split(q, "q")
    l1, l2 = geometry.link1, geometry.link2
    c1, s1 = np.cos(th), np.sin(th)
    c12, s12 = np.cos(th + tk), np.sin(th + tk)
    jac = np.empty(th.shape + (2, 2))
    jac[..., 0, 0] = -l1 * c1 - l2 * c12
    jac[..., 0, 1] = -l2 * c12
    jac[..., 1, 0] = l1 * s1 + l2 * s12
    jac[..., 1, 1] = l2 * s12
    return jac


def jacobian_dot_qdot(
    q: np.ndarray, dq: np.ndarray, geometry: LegGeometry = LegGeometry()
) -> np.ndarray:
    """The velocity-product term J'(q, dq) dq of the foot acceleration, (..., 2), m/s^2.

    Foot acceleration = J(q) ddq + jacobian_dot_qdot(q, dq).
    """
    th, tk = _split(q, "q")
    wh, wk = _split(dq, "dq")
    l1, l2 = geometry.link1, geometry.link2
    w12 = wh + wk
    ax = l1 * np.sin(th) * wh**2 + l2 * np.sin(th + tk) * w12**2
    az = l1 * np.cos(th) * wh**2 + l2 * np.cos(th + tk) * w12**2
    return np.stack([ax, az], axis=-1)


def inverse_kinematics(
    foot: np.ndarray, geometry: LegGeometry = LegGeometry(), *, strict: bool = True
) -> np.ndarray:
    """Joint angles (..., 2), rad, that put the foot at ``foot`` = (..., 2) = (x, z), m.

    Returns the ``theta_knee >= 0`` branch (knee in front of the hip-foot line). With
    ``strict`` a target out of reach raises ValueError; otherwise it is clamped to the
    nearest reachable radius.
    """
    x, z = _split(foot, "foot")
    l1, l2 = geometry.link1, geometry.link2
    r2 = x**2 + z**2
    cos_knee = (r2 - l1**2 - l2**2) / (2.0 * l1 * l2)
    if strict and np.any((cos_knee > 1.0 + 1e-9) | (cos_knee < -1.0 - 1e-9)):
        reach = np.sqrt(np.max(r2))
        raise ValueError(
            f"foot target out of reach: distance {reach:.4f} m from the hip, the leg reaches "
            f"{abs(l1 - l2):.3f}..{l1 + l2:.3f} m; move the swing end points closer to the hip"
        )
    tk = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    # The direction of the hip-foot line measured like a link angle (0 = straight down).
    phi = np.arctan2(-x, -z)
    th = phi - np.arctan2(l2 * np.sin(tk), l1 + l2 * np.cos(tk))
    return np.stack([th, tk], axis=-1)
