"""The actuator is written once (``quadenv.kernels``): the compiled control tick equals the
numpy entry points and a plain-numpy transcription of the formulas of docs/robot.md; the robot's one
control loop (``Quadruped.track``) gives the same run in blocks of one tick as in one block,
and reads the same contacts as ``Quadruped.contacts``."""

from __future__ import annotations

import numpy as np

from quadenv import kernels
from quadenv.motor import (
    DriverNoise,
    MotorParams,
    draw_noise,
    joint_torque,
    measure_current,
    motor_current,
)
from quadenv.robot import Quadruped, Scene, TrackRecord
from quadenv.swing import PDGains, pd_torque


def _reference_chain(q_des, dq_des, q, dq, gains, limit, motor):
    """The PD law of docs/robot.md and motor chain in plain numpy (independent of ``kernels``)."""
    tau = np.clip(np.asarray(gains.kp) * (q_des - q) + np.asarray(gains.kd) * (dq_des - dq),
                  -limit, limit)
    tpa = motor.torque_constant * motor.gear_ratio
    back_emf = tpa * dq
    ilim = motor.current_limit
    upper = np.clip((motor.supply_voltage - back_emf) / motor.resistance, -ilim, ilim)
    lower = np.clip((-motor.supply_voltage - back_emf) / motor.resistance, -ilim, ilim)
    current = np.clip(tau / tpa, lower, upper)
    friction = motor.viscous_friction * dq + motor.coulomb_friction * np.tanh(
        dq / motor.coulomb_smoothing)
    return tau, current, tpa * current - friction


def test_kernel_equals_the_numpy_chain() -> None:
    rng = np.random.default_rng(0)
    motor, gains = MotorParams(), PDGains()
    limit = np.full((4, 2), 18.0)
    for _ in range(200):
        q, dq = rng.normal(0, 1, (4, 2)), rng.normal(0, 30, (4, 2))  # saturates sometimes
        q_des, dq_des = rng.normal(0, 1, (4, 2)), rng.normal(0, 5, (4, 2))
        relative, additive = draw_noise(DriverNoise(), rng, (4, 2))
        commanded, current, applied, measured = (np.empty((4, 2)) for _ in range(4))
        block = [x[None] for x in (q, dq, q_des, dq_des)]  # a block of one tick
        kernels.actuate_tick(0, *block, gains.as_record(), limit, motor.as_record(),
                             relative[None], additive[None], commanded[None], current[None],
                             applied[None], measured[None])
        # The numpy entry points run the same compiled formulas: equal to the bit.
        tau = pd_torque(q_des, dq_des, q, dq, gains, limit)
        expected_current = motor_current(tau, dq, motor)
        np.testing.assert_array_equal(commanded, tau)
        np.testing.assert_array_equal(current, expected_current)
        np.testing.assert_array_equal(applied, joint_torque(expected_current, dq, motor))
        np.testing.assert_array_equal(measured, expected_current * relative + additive)
        # numpy's tanh may differ from the C library's in the last bit.
        ref_tau, ref_current, ref_applied = _reference_chain(q_des, dq_des, q, dq, gains, limit,
                                                             motor)
        for got, want in ((commanded, ref_tau), (current, ref_current), (applied, ref_applied)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_entry_points_broadcast_like_numpy() -> None:
    motor = MotorParams()
    dq = np.linspace(-40.0, 40.0, 24).reshape(3, 4, 2)
    current = motor_current(np.full((4, 2), 30.0), dq, motor)  # (4, 2) against (3, 4, 2)
    assert current.shape == (3, 4, 2)
    gains = PDGains(kp=(30.0, 30.0), kd=(0.0, 0.0))  # PD torque 30 N*m, unclipped
    _, want, _ = _reference_chain(np.ones_like(dq), dq, np.zeros_like(dq), dq, gains, np.inf,
                                  motor)
    np.testing.assert_allclose(current, want, rtol=1e-12, atol=1e-12)
    tau = pd_torque(np.ones((5, 4, 2)), 0.0, 0.0, 0.0, PDGains(), np.full((4, 2), 18.0))
    np.testing.assert_array_equal(tau, np.broadcast_to([18.0, 18.0], (5, 4, 2)))


def test_blocks_of_one_draw_the_noise_tick_by_tick() -> None:
    """A block of one tick draws exactly what ``measure_current`` draws for one tick."""
    noise = DriverNoise()
    current = np.random.default_rng(4).normal(0, 3, (4, 2))
    rng_block, rng_tick = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(3):
        relative, additive = draw_noise(noise, rng_block, (1, 4, 2))
        np.testing.assert_array_equal(current * relative[0] + additive[0],
                                      measure_current(current, noise, rng_tick))


def _run_on_ground(q_des, dq_des, block: int, noise: DriverNoise):
    with Scene() as scene:
        scene.add_ground()
        robot = Quadruped(scene, np.random.default_rng(2), base_position=(0, 0, 0.45),
                          noise=noise)
        robot.reset_joints(np.tile([0.2, 1.2], (4, 1)))
        records = [robot.track(q_des[k:k + block], dq_des[k:k + block])
                   for k in range(0, len(q_des), block)]
        final = robot.base_pose()[0], robot.contacts(foot_force=True)
    joined = TrackRecord.concatenate(records)
    stacked = {name: getattr(joined, name)
               for name in ("q", "dq", "commanded_torque", "current", "measured_current",
                            "applied_torque", "foot_normal", "base_contact", "contact_points")}
    return stacked, final


def test_track_in_blocks_of_one_reproduces_one_block_on_the_ground() -> None:
    """Same commands, same physics: one tick at a time or all at once, the same run."""
    noise = DriverNoise(kind="none", floor_std=0.0)
    rng = np.random.default_rng(1)
    q_des = np.tile([0.2, 1.2], (4, 1)) + rng.normal(0, 0.1, (300, 4, 2))
    dq_des = np.zeros((300, 4, 2))
    (fast, (base_fast, _)), (slow, (base_slow, _)) = (
        _run_on_ground(q_des, dq_des, block, noise) for block in (300, 1))
    for name in fast:
        np.testing.assert_array_equal(fast[name], slow[name], err_msg=name)
    np.testing.assert_array_equal(base_fast, base_slow)
    assert fast["contact_points"].any(), "the run should touch the ground"


def test_track_records_the_contacts_that_contacts_reads() -> None:
    q_des = np.repeat(np.tile([0.2, 1.2], (4, 1))[None], 1000, 0)
    record, (_, contact) = _run_on_ground(q_des, np.zeros_like(q_des), 1000, DriverNoise())
    np.testing.assert_array_equal(record["foot_normal"][-1], contact.foot_normal)
    assert record["contact_points"][-1] == contact.points > 0
    assert record["base_contact"][-1] == contact.base_contact
    # In this crouch the front shanks rest on the ground too: any-link-of-the-leg force is the
    # foot's plus the shank's, and the legs carry the robot's weight (10 kg).
    touching = contact.leg_normal > contact.foot_normal
    np.testing.assert_array_equal(contact.link_contact, touching)
    assert touching.any() and np.all(contact.leg_normal >= contact.foot_normal)
    assert abs(contact.leg_normal.sum() - 10.0 * 9.81) < 5.0
    assert contact.foot_force.shape == (4, 2)
    assert np.all(contact.foot_force[:, 1] >= 0.99 * contact.foot_normal)  # ~normal, up
