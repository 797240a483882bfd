"""The Jacobian force mapping against PyBullet: a static leg pressed onto a fixed box."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.impact import foot_force
from estimator.kinematics import inverse_kinematics
from estimator.pipeline import ImpactEstimator
from estimator_lab.inverse_dynamics import InverseDynamicsModel
from quadenv.motor import DriverNoise
from quadenv.robot import Quadruped, Scene

HIP_Z = 1.0


def press_foot(target_x: float, box_top_depth: float, push: float, seconds: float = 1.5):
    """Hold FL's foot target ``push`` m below a box surface ``box_top_depth`` m under the hip.

    Returns the ``TrackRecord`` of the ticks and the final contact force on FL's foot (x, z) N.
    """
    with Scene() as scene:
        robot = Quadruped(scene, np.random.default_rng(3), base_position=(0.0, 0.0, HIP_Z),
                          fixed_base=True, noise=DriverNoise(kind="none", floor_std=0.0))
        hip = robot.hip_offsets[0]
        top = HIP_Z + hip[2] - box_top_depth
        scene.add_box(np.array([hip[0] + target_x, hip[1], top / 2]),
                      np.array([0.06, 0.06, top / 2]))
        feet = np.tile([target_x, -0.30], (4, 1))
        feet[0, 1] = -(box_top_depth + 0.02 + push)  # foot centre below the surface
        q_des = inverse_kinematics(feet, robot.geometry)
        q_start = q_des.copy()
        q_start[0] = inverse_kinematics(np.array([target_x, -(box_top_depth - 0.005)]))
        robot.reset_joints(q_start)
        ticks = int(seconds * 1000)
        record = robot.track(np.repeat(q_des[None], ticks, 0), np.zeros((ticks, 4, 2)))
        return record, robot.contacts(foot_force=True).foot_force[0], robot


@pytest.mark.parametrize("target_x,push", [(0.0, 0.02), (0.08, 0.01), (-0.06, 0.03)])
def test_jacobian_mapping_recovers_the_static_contact_force(target_x, push) -> None:
    record, true_force, _ = press_foot(target_x, box_top_depth=0.40, push=push)
    q, dq = record.q[-1], record.dq[-1]
    assert np.all(np.abs(dq[0]) < 1e-3), "the leg has not settled"
    idm = InverseDynamicsModel()
    no_load = idm.predict_torque(np.concatenate([q, dq, np.zeros((4, 2))], -1))
    motor_torque = record.current[-1] * idm.torque_per_amp
    estimate = foot_force(q[0], motor_torque[0] - no_load[0])
    assert np.linalg.norm(true_force) > 20.0
    # Stated tolerance: 4 % of |f| plus 0.2 N. The mapping puts the force at the foot centre;
    # PyBullet applies it at the sphere's contact point 0.02 m lower, so the friction force's
    # moment about the centre (up to ~3 % here) is the residual.
    np.testing.assert_allclose(estimate, true_force, atol=0.04 * np.linalg.norm(true_force) + 0.2)


def test_estimator_end_to_end_on_a_pressed_leg() -> None:
    record, true_force, _ = press_foot(0.0, box_top_depth=0.40, push=0.02)
    est = ImpactEstimator.from_pretrained(preset="calibrated", model="extended")
    est.reset(record.q[0], record.dq[0])
    for q, dq, current in zip(record.q, record.dq, record.measured_current, strict=True):
        result = est.step(q, dq, current)
    assert result.detected[0] and not result.detected[1:].any()
    magnitude = np.linalg.norm(true_force)
    # The dead band T_thr (~1.4 N*m hip) and the ANN's static error bias the estimate low:
    # stated tolerance 25 % of the true force.
    assert abs(result.force_magnitude[0] - magnitude) < 0.25 * magnitude, (
        result.force[0], true_force)
