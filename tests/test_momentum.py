"""The generalized-momentum observer (estimator.momentum): its model, its convergence on the
model's own dynamics under a moving base, and the real simulator."""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from estimator.kinematics import LegGeometry
from estimator.momentum import (
    LegInertia,
    MomentumObserver,
    calibration_path,
    leg_terms,
    load_calibration,
    mass_matrix,
)
from estimator.pipeline import CalibrationRateWarning
from estimator.protocol import RobotDescription, SensorBlock
from estimator.registry import make_estimator

INERTIA = LegInertia()
GEOMETRY = LegGeometry()


# ---------------------------------------------------------------- the model, no simulator


def kinetic_energy(q: np.ndarray, v: np.ndarray) -> float:
    """T of the thigh, shank and foot from their COM velocities and absolute rates,
    independently of the mass matrix."""
    l1, l2 = GEOMETRY.link1, GEOMETRY.link2
    th1, th2 = q[0], q[0] + q[1]
    w1, w2 = v[0], v[0] + v[1]

    def point_velocity(c1: float, c2: float) -> np.ndarray:  # of -c1 u(th1) - c2 u(th2)
        return (-c1 * w1 * np.array([np.cos(th1), -np.sin(th1)])
                - c2 * w2 * np.array([np.cos(th2), -np.sin(th2)]))

    i = INERTIA
    parts = [(i.thigh_mass, point_velocity(i.thigh_com, 0.0), i.thigh_inertia, w1),
             (i.shank_mass, point_velocity(l1, i.shank_com), i.shank_inertia, w2),
             (i.foot_mass, point_velocity(l1, l2), i.foot_inertia, w2)]
    return sum(0.5 * m * vel @ vel + 0.5 * inertia * w**2 for m, vel, inertia, w in parts)


def test_mass_matrix_is_symmetric_positive_definite_and_the_kinetic_energy(rng):
    q = rng.uniform([-1.6, 0.05], [1.6, 2.8], (50, 2))
    v = rng.normal(0.0, 5.0, (50, 2))
    m = mass_matrix(q)
    assert np.allclose(m, np.swapaxes(m, -1, -2))
    assert np.all(np.linalg.eigvalsh(m) > 0)
    for qi, vi, mi in zip(q, v, m, strict=True):
        assert 0.5 * vi @ mi @ vi == pytest.approx(kinetic_energy(qi, vi), rel=1e-12)


def test_the_model_terms_are_the_lagrangian_derivatives(rng):
    """dT/dq and dV/dq of leg_terms against central differences of T and V."""
    q, v, g = rng.uniform(-1, 1, 2) + [0, 1.2], rng.normal(0, 3, 2), np.array([1.5, -9.0])

    def potential(qq):
        l1 = GEOMETRY.link1
        u = lambda th: np.array([np.sin(th), np.cos(th)])  # noqa: E731
        i = INERTIA
        r = [(i.thigh_mass, -i.thigh_com * u(qq[0])),
             (i.shank_mass, -l1 * u(qq[0]) - i.shank_com * u(qq[0] + qq[1])),
             (i.foot_mass, -l1 * u(qq[0]) - GEOMETRY.link2 * u(qq[0] + qq[1]))]
        return -sum(m * g @ ri for m, ri in r)

    h = 1e-6
    expected = np.empty(2)
    for j in range(2):
        e = np.eye(2)[j] * h
        expected[j] = ((kinetic_energy(q + e, v) - kinetic_energy(q - e, v))
                       - (potential(q + e) - potential(q - e))) / (2 * h)
    p, force = leg_terms(q, v, g, INERTIA, GEOMETRY)
    assert np.allclose(p, mass_matrix(q) @ v)
    assert np.allclose(force, expected, atol=1e-7)


def synthetic_run(tau_ext: np.ndarray, control_hz: float = 1000.0, seconds: float = 0.6,
                  substeps: int = 20):
    """A leg on a pitching, accelerating base, integrated (RK4) from the model's own
    equations with the motor torque held over each tick and a constant external torque:
    the readings as SensorBlocks (1 tick, then the rest), hip at the IMU."""
    dt = 1.0 / control_hz
    h = dt / substeps
    e = np.array([1.0, 0.0])
    omega = lambda t: 0.8 * np.sin(2 * np.pi * 1.5 * t)  # noqa: E731  rad/s, pitch
    g_eff = lambda t: np.array([2.0 * np.sin(3 * t), -9.81 + 3.0 * np.cos(5 * t)])  # noqa

    def derivative(t, q, p, tau):
        v = np.linalg.solve(mass_matrix(q), p)
        dq = v - omega(t) * e
        _, force = leg_terms(q, v, g_eff(t), INERTIA, GEOMETRY)
        return dq, tau - INERTIA.friction(dq) + force + tau_ext

    n = int(round(seconds * control_hz))
    q = np.array([0.3, 1.2])
    p = mass_matrix(q) @ (np.zeros(2) + omega(0.0) * e)
    qs, dqs, taus, gyros, accels = [], [], [], [], []
    for k in range(n):
        t = k * dt
        dq_now = np.linalg.solve(mass_matrix(q), p) - omega(t) * e
        tau = np.array([2.0 * np.sin(2 * np.pi * 2 * t) + 8.0 * (0.3 - q[0]) - 0.3 * dq_now[0],
                        1.5 * np.cos(2 * np.pi * 3 * t) + 8.0 * (1.2 - q[1]) - 0.3 * dq_now[1]])
        qs.append(q.copy())
        dqs.append(dq_now)
        taus.append(tau)
        gyros.append([0.0, omega(t), 0.0])
        g = g_eff(t)
        accels.append([-g[0], 0.0, -g[1]])
        for s in range(substeps):
            ts = t + s * h
            k1 = derivative(ts, q, p, tau)
            k2 = derivative(ts + h / 2, q + h / 2 * k1[0], p + h / 2 * k1[1], tau)
            k3 = derivative(ts + h / 2, q + h / 2 * k2[0], p + h / 2 * k2[1], tau)
            k4 = derivative(ts + h, q + h * k3[0], p + h * k3[1], tau)
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            p = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    legs = lambda x: np.repeat(np.asarray(x)[:, None], 4, axis=1)  # noqa: E731
    block = SensorBlock(legs(qs), legs(dqs), legs(taus) / INERTIA.torque_per_amp,
                        np.asarray(gyros), np.asarray(accels))
    robot = RobotDescription(np.zeros((4, 3)))
    return block.ticks(0, 1), block.ticks(1), robot


@pytest.fixture(scope="module")
def loaded_run():
    return synthetic_run(np.array([0.8, -0.5]))


@pytest.fixture(scope="module")
def free_run():
    return synthetic_run(np.zeros(2))


def test_residual_converges_to_a_constant_external_torque(loaded_run):
    first, rest, robot = loaded_run
    gain = 50.0
    observer = MomentumObserver(control_hz=1000.0, gain=gain, threshold=(0.2, 0.2))
    observer.reset(first, robot)
    estimate = observer.run(rest)
    r = estimate.detail.residual
    settled = r[int(5 / gain * 1000):]  # after 5 time constants
    assert np.allclose(settled, [0.8, -0.5], rtol=0.03, atol=0.01)
    assert np.all(estimate.detected[int(5 / gain * 1000):])
    # First order: after one time constant, 1 - 1/e of the step.
    assert r[int(1000 / gain) - 1, 0, 0] == pytest.approx(0.8 * (1 - np.exp(-1)), rel=0.05)


def test_residual_stays_near_zero_without_external_torque_on_a_moving_base(free_run):
    first, rest, robot = free_run
    for control_hz, gain in ((1000.0, 200.0),):
        observer = MomentumObserver(control_hz=control_hz, gain=gain, threshold=(0.1, 0.1))
        observer.reset(first, robot)
        estimate = observer.run(rest)
        assert np.max(np.abs(estimate.detail.residual)) < 0.02
        assert not estimate.detected.any()
        assert np.all(estimate.force == 0.0)


def test_blocks_of_any_length_give_the_same_residual(loaded_run):
    first, rest, robot = loaded_run
    whole = MomentumObserver(control_hz=1000.0, gain=80.0, threshold=(1.0, 1.0))
    whole.reset(first, robot)
    expected = whole.run(rest).detail.residual
    split = MomentumObserver(control_hz=1000.0, gain=80.0, threshold=(1.0, 1.0))
    split.reset(first, robot)
    cuts = [0, 1, 13, 14, 39, 64, rest.n_ticks]
    got = np.concatenate([split.run(rest.ticks(a, b)).detail.residual
                          for a, b in zip(cuts[:-1], cuts[1:], strict=True)])
    assert np.allclose(got, expected, atol=1e-10)


def test_missing_samples_never_give_nan(loaded_run, rng):
    first, rest, robot = loaded_run
    q, dq, current = (x.copy() for x in (rest.q, rest.dq, rest.current))
    for x in (q, dq, current):
        x[rng.random(x.shape) < 0.2] = np.nan
    q[:30] = np.nan  # a whole block missing at the start
    block = SensorBlock(q, dq, current, rest.gyro, rest.accel)
    observer = make_estimator("momentum-observer", 1000.0,
                              {"gain": 100.0, "threshold": (0.3, 0.3)})
    observer.reset(first, robot)
    for a in range(0, block.n_ticks, 25):
        estimate = observer.run(block.ticks(a, a + 25))  # CheckedEstimator: finite, dtypes
        assert np.all(np.isfinite(estimate.detail.residual))


# ---------------------------------------------------------------- files and the registry


def test_leg_inertia_defaults_are_the_urdf_and_the_motor_datasheet():
    from quadenv.motor import MotorParams
    from quadenv.robot import urdf_path

    root = ET.parse(urdf_path()).getroot()

    def inertial(name):
        link = root.find(f"link[@name='{name}']").find("inertial")
        z = float(link.find("origin").get("xyz").split()[2])
        return float(link.find("mass").get("value")), -z, float(link.find("inertia").get("iyy"))

    for leg in ("FL", "FR", "HL", "HR"):
        assert inertial(f"{leg}_thigh") == (INERTIA.thigh_mass, INERTIA.thigh_com,
                                            INERTIA.thigh_inertia)
        assert inertial(f"{leg}_shank") == (INERTIA.shank_mass, INERTIA.shank_com,
                                            INERTIA.shank_inertia)
        mass, com, iyy = inertial(f"{leg}_foot")
        assert (mass, com, iyy) == (INERTIA.foot_mass, 0.0, INERTIA.foot_inertia)
        foot = root.find(f"joint[@name='{leg}_foot_fixed']").find("origin").get("xyz")
        knee = root.find(f"joint[@name='{leg}_knee']").find("origin").get("xyz")
        assert -float(foot.split()[2]) == GEOMETRY.link2
        assert -float(knee.split()[2]) == GEOMETRY.link1
    motor = MotorParams()
    assert INERTIA.torque_per_amp == pytest.approx(motor.torque_per_amp, rel=1e-12)
    assert (INERTIA.viscous_friction, INERTIA.coulomb_friction, INERTIA.coulomb_smoothing) \
        == (motor.viscous_friction, motor.coulomb_friction, motor.coulomb_smoothing)
    from quadenv.motor import friction_torque
    w = np.linspace(-5, 5, 41)
    assert np.allclose(INERTIA.friction(w), friction_torque(w, motor))


def test_registry_and_shipped_calibrations():
    for hz in (500.0, 1000.0):
        data = load_calibration(calibration_path(hz))
        assert data["control_hz"] == hz and data["gain"] > 0
        assert data["data"]["seeds"][1] <= 1_010_000  # never the test seeds
        est = make_estimator("momentum-observer", hz)
        assert est.name == "momentum-observer" and not est.has_std
        assert est.dt == pytest.approx(1 / hz)
        assert np.allclose(est.threshold, data["threshold"]) and est.gain == data["gain"]
    with pytest.warns(CalibrationRateWarning):
        calibration_path(800.0)
    # with_std: the detection floor, the foot force whose torques equal the dead band.
    from estimator.impact import foot_force_std
    from estimator.protocol import RobotDescription, SensorBlock

    est = make_estimator("momentum-observer", 500.0, {"with_std": True})
    q = np.tile([0.5, 1.1], (3, 4, 1))
    block = SensorBlock(q, np.zeros((3, 4, 2)), np.zeros((3, 4, 2)), np.zeros((3, 3)),
                        np.tile([0.0, 0.0, 9.81], (3, 1)))
    est.reset(block.ticks(0, 1), RobotDescription(np.zeros((4, 3))))
    std = est.run(block).force_std
    assert est.has_std and std.shape == (3, 4, 2) and np.all(std > 0)
    np.testing.assert_allclose(std, foot_force_std(q, np.diag(est.threshold ** 2)))


# ---------------------------------------------------------------- the real simulator


@pytest.fixture(scope="module")
def walking():
    from estimator_lab.momentum_calibration import collect

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return collect(range(4000, 4001), 500.0, 60, groups=("zero",))[0]


def test_walking_free_swing_is_quiet_and_touchdowns_are_detected_fast(walking):
    from estimator_lab.in_env import FREE_MARGIN_MS, free_swing, ms_to_ticks, touchdown_delays
    from estimator_lab.momentum_calibration import replay, scored

    observer = MomentumObserver(control_hz=500.0)
    residual, detected = replay(observer, walking)
    cut = scored(walking)
    truth = walking["leg"][cut] >= 1.0
    free = free_swing(walking["swing"][cut], truth, ms_to_ticks(FREE_MARGIN_MS, 500.0))
    assert free.sum() > 200
    assert np.mean(detected[cut][free]) < 0.01
    assert np.median(np.abs(residual[cut][free])) < 0.2  # N*m
    delays, misses = [], 0
    for leg in range(4):
        d, m = touchdown_delays(detected[cut][:, leg], truth[:, leg], dt_ms=2.0)
        delays += d
        misses += m
    assert len(delays) >= 8 and misses <= len(delays) // 10  # a brief scuff may pass
    assert np.median(delays) <= 4.0  # ms: a tick or two at 500 Hz


def test_stance_force_matches_the_ground_reaction(walking):
    from estimator_lab.momentum_calibration import scored

    observer = MomentumObserver(control_hz=500.0, threshold=(0.0, 0.0))  # no dead band
    observer.reset(walking["first"], walking["robot"])
    force = np.concatenate([observer.run(b.ticks(1) if i == 0 else b).force
                            for i, b in enumerate(walking["blocks"])])
    legs = walking["leg"][1:]
    stance = legs[scored(walking).start - 1:] >= 20.0
    f = force[scored(walking).start - 1:][stance]
    assert np.median(f[:, 1]) > 0  # the ground pushes the foot up
    assert np.median(f[:, 1] / legs[scored(walking).start - 1:][stance]) == \
        pytest.approx(1.0, abs=0.15)


def test_in_the_env_through_the_protocol():
    import gymnasium as gym

    env = gym.make("quadenv:QuadImpactFlat-v0", control_hz=500.0,
                   estimator="momentum-observer")
    try:
        assert env.unwrapped.estimator.name == "momentum-observer"
        env.reset(seed=4001)
        for _ in range(10):
            env.step(np.zeros(env.action_space.shape))
            _, estimate = env.unwrapped.last_block
            assert estimate.force.dtype == np.float64 and estimate.detected.dtype == bool
            assert estimate.detail.residual.shape == estimate.force.shape
    finally:
        env.close()
