"""The quadruped in PyBullet: one physics client per scene, joints and links found by name.

Array conventions: per-leg quantities have shape (4, 2) = (leg, [hip, knee]) in the order of
``LEG_NAMES``; per-foot quantities have shape (4,) or (4, 2) = (leg, [x, z]) in the leg plane
(x forward, z up, body frame). Units: rad, rad/s, N*m, A, m, N.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from estimator.kinematics import LegGeometry
from estimator.protocol import ContactTruth, SensorBlock
from quadenv import kernels
from quadenv.bullet import connect, pybullet
from quadenv.motor import DriverNoise, MotorParams, draw_noise
from quadenv.rates import CONTROL_RATE_HZ
from quadenv.sensors import SensorModel, SensorParams, estimator_inputs
from quadenv.swing import PDGains

LEG_NAMES: tuple[str, ...] = ("FL", "FR", "HL", "HR")
JOINTS_PER_LEG = 2


def urdf_path() -> Path:
    """Path of the shipped quadruped URDF (works from a checkout and from an installed wheel)."""
    path = Path(str(resources.files("quadenv.assets") / "urdf" / "quadruped.urdf"))
    if not path.is_file():
        raise FileNotFoundError(f"quadruped URDF missing at {path}: reinstall the package")
    return path


class Scene:
    """Owns one PyBullet physics client (DIRECT unless ``gui``), its time step and gravity.

    Use as a context manager or call ``close()``; nothing here touches a global connection.
    """

    def __init__(self, time_step: float = 1.0 / CONTROL_RATE_HZ, gui: bool = False) -> None:
        if not (0 < time_step <= 0.01):
            raise ValueError(f"time_step must be in (0, 0.01] s, got {time_step}")
        self.time_step = time_step
        self.client = connect(gui)
        self.reset()

    def reset(self) -> None:
        """Remove every body and restore the time step and gravity."""
        self.client.resetSimulation()
        self.steps = 0  # physics steps taken through ``step`` and ``Quadruped.track``
        self.client.setTimeStep(self.time_step)
        self.client.setGravity(0.0, 0.0, -9.81)
        self.ground_id: int | None = None

    def add_ground(self, friction: float = 0.8) -> int:
        """A static ground plane at z = 0 (a large thin box, so no pybullet_data is needed)."""
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[50.0, 50.0, 0.05])
        visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=[50.0, 50.0, 0.05],
                                     rgbaColor=[0.35, 0.45, 0.35, 1.0])
        self.ground_id = c.createMultiBody(0.0, shape, visual, [0.0, 0.0, -0.05])
        c.changeDynamics(self.ground_id, -1, lateralFriction=friction)
        return self.ground_id

    def add_box(
        self,
        center: np.ndarray,
        half_extents: np.ndarray,
        friction: float = 0.8,
        stiffness: float | None = None,
        damping: float | None = None,
    ) -> int:
        """A static box obstacle; ``center`` and ``half_extents`` in m, world frame.

        With ``stiffness`` (N/m) and ``damping`` (N*s/m) its contacts are compliant (soil,
        a rubber mat) instead of PyBullet's rigid default.
        """
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(half_extents))
        body = c.createMultiBody(0.0, shape, -1, list(center))
        c.changeDynamics(body, -1, lateralFriction=friction)
        if stiffness is not None:
            if not (stiffness > 0 and damping is not None and damping >= 0):
                raise ValueError("a compliant box needs stiffness > 0 N/m and damping >= 0 N*s/m")
            c.changeDynamics(body, -1, contactStiffness=stiffness, contactDamping=damping)
        return body

    def step(self) -> None:
        """One physics step (use this, not the client's ``stepSimulation``: the robot's
        cached contact points are keyed on ``steps``)."""
        self.client.stepSimulation()
        self.steps += 1

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Contacts(NamedTuple):
    """One read of PyBullet's contact points of the robot with anything (``Quadruped.contacts``).

    Attributes:
        foot_normal: summed normal force on each foot link, (4,) N.
        leg_normal: summed normal force on any link of each leg (thigh, shank, foot), (4,) N.
        link_contact: whether the thigh or the shank of each leg touches anything, (4,) bool.
        base_contact: whether the base link touches anything.
        points: number of contact points of any link of the robot.
        foot_force: total contact force on each foot (normal + friction) in the leg plane,
            (4, 2) = (x, z) N in the body frame; None unless asked for.
    """

    foot_normal: np.ndarray
    leg_normal: np.ndarray
    link_contact: np.ndarray
    base_contact: bool
    points: int
    foot_force: np.ndarray | None


@dataclass(frozen=True)
class TrackRecord:
    """A block of control ticks run by ``Quadruped.track``; leading axis = tick.

    The readings are what the robot's software sees (``quadenv.sensors``; with ideal
    sensors, ``sensors=None``, they equal the truth and the driver's noisy current); the
    ``true_*`` fields are PyBullet's exact values, for diagnostics and privileged use.
    Every reading is taken at the tick's start, before its physics step; the contact fields
    after it.

    Attributes:
        q, dq: encoder readings the tick's PD law used, (T, 4, 2) rad, rad/s; never NaN (on
            a dropped sample the driver holds the last value).
        true_q, true_dq: PyBullet's joint state at the tick's start, (T, 4, 2).
        commanded_torque: the PD torque asked of the driver, (T, 4, 2) N*m.
        current: true motor current, (T, 4, 2) A.
        measured_current: the driver's current reading, (T, 4, 2) A; never NaN.
        sample_valid: (T, 4, 2) bool, False where the joint's sample was dropped or its
            current reading sits at the ADC rail (the driver flags both).
        faults: (T, 4, 2) uint8, the injected faults (bits ``sensors.FAULT_DROPPED``,
            ``FAULT_STUCK``, ``FAULT_SATURATED``): ground truth, for diagnostics.
        imu_gyro: gyro reading, body frame, (T, 3) rad/s.
        imu_accel: accelerometer reading, body-frame specific force, (T, 3) m/s^2.
        attitude: (roll, pitch) from the IMU's attitude filter, (T, 2) rad.
        true_gyro, true_accel, true_attitude: their exact values (the accelerometer's from
            the base velocity's difference over the previous step).
        applied_torque: torque the simulator applied (after friction), (T, 4, 2) N*m.
        foot_normal: summed normal force on each foot link after the tick, (T, 4) N.
        leg_normal: summed normal force on any link of each leg (thigh, shank, foot) after
            the tick, (T, 4) N.
        base_contact: whether the base link touched anything after the tick, (T,) bool.
        contact_points: number of contact points of any robot link after the tick, (T,).
    """

    q: np.ndarray
    dq: np.ndarray
    commanded_torque: np.ndarray
    current: np.ndarray
    measured_current: np.ndarray
    applied_torque: np.ndarray
    foot_normal: np.ndarray
    leg_normal: np.ndarray
    base_contact: np.ndarray
    contact_points: np.ndarray
    true_q: np.ndarray
    true_dq: np.ndarray
    sample_valid: np.ndarray
    faults: np.ndarray
    imu_gyro: np.ndarray
    imu_accel: np.ndarray
    attitude: np.ndarray
    true_gyro: np.ndarray
    true_accel: np.ndarray
    true_attitude: np.ndarray

    @classmethod
    def _from_fields(cls, **fields: np.ndarray) -> TrackRecord:
        """The record without the frozen dataclass's per-field ``__init__`` (~3 us a block,
        which blocks of one tick pay every tick); every field must be given."""
        record = object.__new__(cls)
        record.__dict__.update(fields)
        return record

    @classmethod
    def concatenate(cls, records: list[TrackRecord]) -> TrackRecord:
        """One record over the ticks of consecutive ``records`` (in tick order)."""
        if len(records) == 1:
            return records[0]
        return cls._from_fields(**{f.name: np.concatenate([getattr(r, f.name) for r in records])
                                   for f in dataclass_fields(cls)})

    def estimator_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, measured_current), NaN where ``sample_valid`` is False: the estimator's
        inputs (``ImpactEstimator.run`` treats NaN as missing; see
        ``sensors.estimator_inputs``)."""
        return estimator_inputs(self.q, self.dq, self.measured_current, self.sample_valid)

    def sensor_block(self, truth: bool = True) -> SensorBlock:
        """The block's readings as ``estimator.protocol.SensorBlock``: the estimator's
        inputs (NaN where ``sample_valid`` is False), the IMU and, with ``truth``, the
        contact truth (foot and any-link normal force) the oracle reads."""
        q, dq, current = self.estimator_inputs()
        return SensorBlock(q, dq, current, self.imu_gyro, self.imu_accel,
                           ContactTruth(self.foot_normal, self.leg_normal) if truth else None)

    def first_sensor_block(self) -> SensorBlock:
        """The first tick's held readings (never NaN), where an estimator starts."""
        return SensorBlock(self.q[:1], self.dq[:1], self.measured_current[:1],
                           self.imu_gyro[:1], self.imu_accel[:1],
                           ContactTruth(self.foot_normal[:1], self.leg_normal[:1]))


class Quadruped:
    """The robot body in a ``Scene``, driven in TORQUE_CONTROL through the motor model.

    Args:
        scene: the scene (physics client) to load into.
        base_position: initial base position, m, world frame.
        fixed_base: hang the body in place (no-load data collection).
        motor: actuator constants; noise: driver current-measurement noise.
        rng: random generator for the driver noise and the sensors (seed it for
            reproducible runs).
        foot_friction: lateral friction coefficient of the feet.
        mass_scale: factor on every link's mass and inertia (domain randomisation).
        sensors: the robot's sensors (``quadenv.sensors.SensorParams``): encoders, current
            ADC, IMU, faults; their per-episode offsets and biases are drawn from ``rng``
            here. None (the default here; ``QuadImpactEnv`` defaults to ``SensorParams()``)
            gives ideal sensors: the PD law reads PyBullet's exact joint state, the current
            reading is the driver's noise alone, the IMU is exact, and nothing more is drawn
            from ``rng`` than that noise.
    """

    def __init__(
        self,
        scene: Scene,
        rng: np.random.Generator,
        base_position: tuple[float, float, float] = (0.0, 0.0, 0.45),
        fixed_base: bool = False,
        motor: MotorParams | None = None,
        noise: DriverNoise | None = None,
        foot_friction: float = 0.8,
        mass_scale: float = 1.0,
        sensors: SensorParams | None = None,
    ) -> None:
        if sensors is not None and not isinstance(sensors, SensorParams):
            raise TypeError(f"sensors must be a SensorParams or None, got "
                            f"{type(sensors).__name__}")
        if not (foot_friction >= 0 and mass_scale > 0):
            raise ValueError(f"need foot_friction >= 0 and mass_scale > 0, got {foot_friction}, "
                             f"{mass_scale}")
        self.scene = scene
        self.client = scene.client
        self.rng = rng
        self.motor = motor if motor is not None else MotorParams()
        self.noise = noise if noise is not None else DriverNoise()
        self.body_id = self.client.loadURDF(
            str(urdf_path()),
            basePosition=list(base_position),
            useFixedBase=fixed_base,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        self._find_by_name()
        self.geometry = self._measure_geometry()
        # PyBullet's default velocity motors would fight the torque commands: switch them off.
        self.client.setJointMotorControlArray(
            self.body_id,
            self.joint_ids,
            pybullet.VELOCITY_CONTROL,
            forces=[0.0] * len(self.joint_ids),
        )
        for link in [-1, *self.joint_ids, *self.foot_ids]:
            self.client.changeDynamics(self.body_id, link, linearDamping=0.0, angularDamping=0.0)
        for foot in self.foot_ids:
            self.client.changeDynamics(self.body_id, foot, lateralFriction=foot_friction)
        if mass_scale != 1.0:
            for link in [-1, *range(self.client.getNumJoints(self.body_id))]:
                info = self.client.getDynamicsInfo(self.body_id, link)
                self.client.changeDynamics(
                    self.body_id, link, mass=info[0] * mass_scale,
                    localInertiaDiagonal=[v * mass_scale for v in info[2]])
        self._points: Sequence[tuple] = ()  # the contact points track read last
        self._points_at = -1  # the scene's step count when it did
        self._foot_force = np.zeros((4, 2))  # what track(foot_force=True) summed last
        self._foot_force_at = -1  # the scene's step count when it did
        self.sensors = SensorModel(sensors, self.noise, self.motor.gear_ratio,
                                   scene.time_step, rng)
        self.sensors.reset_encoders(*self.joint_state())
        self.sensors.start_imu(np.array(self.client.getBaseVelocity(self.body_id)[0]))

    def _find_by_name(self) -> None:
        index = {}
        for j in range(self.client.getNumJoints(self.body_id)):
            info = self.client.getJointInfo(self.body_id, j)
            index[info[1].decode()] = j
            index["link:" + info[12].decode()] = j
        try:
            self.joint_ids = [
                index[f"{leg}_{joint}"] for leg in LEG_NAMES for joint in ("hip", "knee")
            ]
            self.foot_ids = [index[f"link:{leg}_foot"] for leg in LEG_NAMES]
            self.shank_ids = [index[f"link:{leg}_shank"] for leg in LEG_NAMES]
            thigh_ids = [index[f"link:{leg}_thigh"] for leg in LEG_NAMES]
        except KeyError as missing:
            raise ValueError(
                f"URDF lacks joint or link {missing}; expected names like FL_hip"
            ) from None
        # Link index -> (leg, is the foot), for reading contact points.
        self._links: dict[int, tuple[int, bool]] = {}
        for leg, links in enumerate(zip(thigh_ids, self.shank_ids, self.foot_ids, strict=True)):
            for link in links:
                self._links[link] = (leg, link == self.foot_ids[leg])
        limits = [self.client.getJointInfo(self.body_id, j) for j in self.joint_ids]
        self.joint_lower = np.array([info[8] for info in limits]).reshape(4, 2)
        self.joint_upper = np.array([info[9] for info in limits]).reshape(4, 2)
        self.torque_limit = np.array([info[10] for info in limits]).reshape(4, 2)

    def _measure_geometry(self) -> LegGeometry:
        """Link lengths read off the URDF's joint frames (so kinematics and model agree)."""
        return LegGeometry(
            link1=float(np.linalg.norm(self._joint_in_parent_link(self.joint_ids[1]))),
            link2=float(np.linalg.norm(self._joint_in_parent_link(self.foot_ids[0]))),
        )

    def _joint_in_parent_link(self, joint: int) -> np.ndarray:
        """Joint origin in its parent link's URDF frame, m.

        PyBullet reports joint frames relative to the parent's inertial frame; add the
        parent's inertial offset back (the URDF inertials are unrotated).
        """
        info = self.client.getJointInfo(self.body_id, joint)
        inertial_offset = self.client.getDynamicsInfo(self.body_id, info[16])[3]
        return np.array(info[14]) + np.array(inertial_offset)

    @property
    def total_mass(self) -> float:
        """The robot's mass, kg: the base and every link (after any ``mass_scale``)."""
        c = self.client
        links = range(-1, c.getNumJoints(self.body_id))
        return float(sum(c.getDynamicsInfo(self.body_id, link)[0] for link in links))

    @property
    def hip_offsets(self) -> np.ndarray:
        """Hip joint positions in the body frame, (4, 3), m."""
        return np.array([self._joint_in_parent_link(j) for j in self.joint_ids[0::2]])

    def reset_joints(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleport the joints to ``q`` (4, 2) rad with velocities ``dq`` (4, 2) rad/s."""
        q = _check_leg_array(q, "q")
        dq = np.zeros((4, 2)) if dq is None else _check_leg_array(dq, "dq")
        for jid, angle, rate in zip(self.joint_ids, q.ravel(), dq.ravel(), strict=True):
            self.client.resetJointState(self.body_id, jid, float(angle), float(rate))
        self.sensors.reset_encoders(q, dq)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """PyBullet's exact joint angles (4, 2) rad and velocities (4, 2) rad/s: the
        simulator's truth, not what the robot's encoders report (``TrackRecord.q``, ``dq``;
        observations use those)."""
        states = self.client.getJointStates(self.body_id, self.joint_ids)
        q = np.array([s[0] for s in states]).reshape(4, 2)
        dq = np.array([s[1] for s in states]).reshape(4, 2)
        return q, dq

    def track(self, q_des: np.ndarray, dq_des: np.ndarray, gains: PDGains = PDGains(), *,
              foot_force: bool = False) -> TrackRecord:
        """Run one PD control tick per row of ``q_des``, ``dq_des`` (T, 4, 2) rad, rad/s.

        The robot's control loop (a single tick is a block of one). Every tick reads the
        joint state and the base's motion from PyBullet, turns them into the encoder
        readings (``sensors``), runs the PD law on the readings and the motor chain
        (``kernels.sensed_actuate_tick``), applies the joint torques, advances the physics
        by one time step and reads the contacts. The current and IMU readings, which do not
        feed back, are made for the whole block afterwards (``kernels.sense_currents``,
        ``kernels.sense_imu``). The sensor state persists across calls, and the sensors'
        noise comes one row per tick from their own streams, so blocks of one tick give the
        same record as one long block.

        With ideal sensors (``sensors=None``) the PD law reads PyBullet's state
        (``kernels.actuate_tick``) and the driver noise of the block is drawn up front from
        ``rng`` (``motor.draw_noise``): blocks of one draw the same stream as
        ``motor.measure_current`` tick by tick would; longer blocks draw a different one, as
        reproducible from the seed.

        With ``foot_force`` the last tick's contact scan also sums each foot's total contact
        force, which ``foot_force()`` then returns without reading the contacts again.
        """
        q_des = np.asarray(q_des, dtype=float)
        dq_des = np.asarray(dq_des, dtype=float)
        if q_des.ndim != 3 or q_des.shape[1:] != (4, 2) or dq_des.shape != q_des.shape:
            raise ValueError(f"q_des and dq_des must be (ticks, 4, 2); got {q_des.shape}, "
                             f"{dq_des.shape}")
        n = q_des.shape[0]
        sensors = self.sensors
        ideal = sensors.ideal
        # One buffer per kind of field (each row a contiguous block array): fewer allocations.
        joint = np.empty((kernels.JOINT_ROWS, n, 4, 2))
        true_q, true_dq, q, dq, commanded, current, applied, measured = joint  # J_* order
        tq_flat, tdq_flat, applied_flat = (true_q.reshape(n, 8), true_dq.reshape(n, 8),
                                           applied.reshape(n, 8))
        gain_record, motor_record = gains.as_record(), self.motor.as_record()
        faults = np.zeros((n, 4, 2), np.uint8)
        if ideal:
            relative, additive = draw_noise(self.noise, self.rng, q_des.shape)
        else:
            uniforms, normals = sensors.draw(n)
            enc_state, sensor_record = sensors.encoder_state, sensors.record
        cid, body, joints, links = self.client._client, self.body_id, self.joint_ids, self._links
        # Flat lists, one conversion each after the loop (nested ones convert ~2x slower).
        feet, legs, base, counts, motion = [], [], [], [], []
        force_tick = n - 1 if foot_force else -1  # the tick whose scan sums the foot forces
        for k in range(n):
            states = pybullet.getJointStates(body, joints, cid)  # positional: ~0.3 us less
            # Each state is PyBullet's 4-tuple; strict=True would cost ~0.5 us a tick.
            tq_flat[k], tdq_flat[k], _, _ = zip(*states, strict=False)
            linear, angular = pybullet.getBaseVelocity(body, cid)
            motion += linear
            motion += angular
            motion += pybullet.getBasePositionAndOrientation(body, cid)[1]
            if ideal:
                kernels.actuate_tick(k, true_q, true_dq, q_des, dq_des, gain_record,
                                     self.torque_limit, motor_record, relative, additive,
                                     commanded, current, applied, measured)
            else:
                kernels.sensed_actuate_tick(k, joint, q_des, dq_des, uniforms, faults,
                                            enc_state, sensor_record, gain_record,
                                            self.torque_limit, motor_record)
            pybullet.setJointMotorControlArray(body, joints, pybullet.TORQUE_CONTROL,
                                               forces=applied_flat[k].tolist(),
                                               physicsClientId=cid)
            pybullet.stepSimulation(physicsClientId=cid)
            points = pybullet.getContactPoints(bodyA=body, physicsClientId=cid)
            foot, leg, _, touches, force = _scan_contacts(points, links, k == force_tick)
            feet += foot
            legs += leg
            base.append(touches)
            counts.append(len(points))
        self.scene.steps += n
        self._points, self._points_at = points, self.scene.steps
        if foot_force:
            self._foot_force, self._foot_force_at = self._in_body_frame(force), self.scene.steps
        motion = np.array(motion, dtype=float).reshape(n, kernels.BASE_COLUMNS)
        imu, attitude = np.empty((kernels.IMU_ROWS, n, 3)), np.empty((2, n, 2))
        if ideal:
            q[:], dq[:] = true_q, true_dq
            valid = np.ones((n, 4, 2), bool)
            kernels.sense_imu(motion, _NO_NORMALS, sensors.bias, sensors.imu_state,
                              sensors.record, True, imu, attitude)
        else:
            valid = np.empty((n, 4, 2), bool)
            kernels.sense_block(current, uniforms, normals, sensors.current_offset, faults,
                                sensors.current_state, motion, sensors.bias, sensors.imu_state,
                                sensors.record, measured, valid, imu, attitude)
        return TrackRecord._from_fields(
            q=q, dq=dq, commanded_torque=commanded, current=current,
            measured_current=measured, applied_torque=applied,
            foot_normal=np.array(feet, dtype=float).reshape(n, 4),
            leg_normal=np.array(legs, dtype=float).reshape(n, 4),
            base_contact=np.array(base, dtype=bool),
            contact_points=np.array(counts, dtype=np.int64),
            true_q=true_q, true_dq=true_dq, sample_valid=valid, faults=faults,
            imu_gyro=imu[kernels.IMU_GYRO], imu_accel=imu[kernels.IMU_ACCEL],
            attitude=attitude[0], true_gyro=imu[kernels.IMU_TRUE_GYRO],
            true_accel=imu[kernels.IMU_TRUE_ACCEL], true_attitude=attitude[1])

    def contacts(self, foot_force: bool = False) -> Contacts:
        """The robot's contacts now: PyBullet's contact points of the last physics step
        (those ``track`` read after its last tick, when no step came since; else one read).

        With ``foot_force`` also the total contact force on each foot (see ``Contacts``).
        """
        if self._points_at == self.scene.steps:
            points = self._points
        else:
            points = self.client.getContactPoints(bodyA=self.body_id)
        foot, leg, link, base, force = _scan_contacts(points, self._links, foot_force)
        if force is not None:
            force = self._in_body_frame(force)
        return Contacts(foot_normal=np.array(foot), leg_normal=np.array(leg),
                        link_contact=np.array(link), base_contact=base, points=len(points),
                        foot_force=force)

    def foot_force(self) -> np.ndarray:
        """The total contact force on each foot now (``Contacts.foot_force``: (4, 2) = (x, z)
        N, body frame), without the rest of ``contacts``: the one ``track(...,
        foot_force=True)`` summed at its last tick when no step came since; else one read.
        Do not modify the array."""
        if self._foot_force_at == self.scene.steps:
            return self._foot_force
        return self.contacts(foot_force=True).foot_force

    def _in_body_frame(self, force: list[float]) -> np.ndarray:
        """Foot forces in the world frame, flat (4 x 3) N (``_scan_contacts``), as (4, 2) =
        (x, z) in the body frame at the current base orientation."""
        # Body frame = R^T world, R row-major from the quaternion; only rows x and z.
        _, orn = pybullet.getBasePositionAndOrientation(self.body_id, self.client._client)
        r = pybullet.getMatrixFromQuaternion(orn)
        return np.array([
            [f[0] * r[0] + f[1] * r[3] + f[2] * r[6], f[0] * r[2] + f[1] * r[5] + f[2] * r[8]]
            for f in (force[0:3], force[3:6], force[6:9], force[9:12])])

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Base position (3,) m, roll-pitch-yaw (3,) rad, linear velocity (3,) m/s (world
        frame) and angular velocity (3,) rad/s in the body frame: PyBullet's truth (what an
        ideal gyro would report; the robot's readings are ``TrackRecord.imu_gyro`` and
        ``attitude``)."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body_id)
        lin, ang = self.client.getBaseVelocity(self.body_id)
        rot = np.array(self.client.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return (np.array(pos), np.array(self.client.getEulerFromQuaternion(orn)), np.array(lin),
                rot.T @ np.array(ang))

    def base_position_rpy(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Base position (x, y, z) m and roll-pitch-yaw rad, world frame, PyBullet's truth as
        plain tuples: what a step's task and fall rules read (``base_state`` without the
        velocities, ~2 PyBullet calls and no arrays)."""
        cid = self.client._client
        pos, orn = pybullet.getBasePositionAndOrientation(self.body_id, cid)
        return pos, pybullet.getEulerFromQuaternion(orn, cid)

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Base position (3,) m and orientation quaternion (x, y, z, w) in the world frame."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body_id)
        return np.array(pos), np.array(orn)

    def _world_to_body(self) -> np.ndarray:
        _, orn = self.client.getBasePositionAndOrientation(self.body_id)
        return np.array(self.client.getMatrixFromQuaternion(orn)).reshape(3, 3).T

    def foot_positions(self) -> np.ndarray:
        """Foot centres in each leg's hip frame, leg plane (x, z), (4, 2), m (from PyBullet)."""
        base, _ = self.client.getBasePositionAndOrientation(self.body_id)
        rot = self._world_to_body()
        states = self.client.getLinkStates(self.body_id, self.foot_ids)
        feet_body = (np.array([s[4] for s in states]) - np.array(base)) @ rot.T
        rel = feet_body - self.hip_offsets
        return rel[:, [0, 2]]

    def remove(self) -> None:
        self.client.removeBody(self.body_id)


_NO_NORMALS = np.zeros((1, kernels.NORMAL_COLUMNS))  # ideal sensors: the IMU reads no noise


def _scan_contacts(
    points: Sequence[tuple], links: dict[int, tuple[int, bool]], foot_force: bool = False
) -> tuple[list[float], list[float], list[bool], bool, list[float] | None]:
    """Sum PyBullet contact points (``getContactPoints(bodyA=robot)``) per leg.

    ``links`` maps a link index to (leg, is the foot). Returns the foot normal force (4,) N,
    the normal force on any link of each leg (4,) N, whether a thigh or shank touches (4,),
    whether the base (link -1) touches and, with ``foot_force``, the total force on each
    foot in the world frame, flat (4 x 3) N (else None). Sums run in PyBullet's point order;
    plain floats (numpy costs ~1 us per small array).
    """
    foot, leg, link, base = [0.0] * 4, [0.0] * 4, [False] * 4, False
    force = [0.0] * 12 if foot_force else None
    for point in points:
        role = links.get(point[3])
        if role is None:
            base = base or point[3] == -1
            continue
        i, is_foot = role
        leg[i] += point[9]
        if not is_foot:
            link[i] = True
            continue
        foot[i] += point[9]
        if force is not None:
            # contactNormalOnB points from B towards A: the force on A (the foot) is along it.
            normal, f1, f2 = point[9], point[10], point[12]
            n, d1, d2 = point[7], point[11], point[13]
            for axis in range(3):
                force[3 * i + axis] += normal * n[axis]
                force[3 * i + axis] += f1 * d1[axis] + f2 * d2[axis]
    return foot, leg, link, base, force


def _check_leg_array(value: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (4, 2):
        raise ValueError(
            f"{name} must have shape (4, 2) = (leg {LEG_NAMES}, [hip, knee]); got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf: {arr}")
    return arr
