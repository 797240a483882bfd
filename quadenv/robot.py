"""The quadruped in PyBullet: one physics client per scene, joints and links found by name.

Array conventions: per-leg quantities have shape (4, 2) = (leg, [hip, knee]) in the order of
``LEG_NAMES``; per-foot quantities have shape (4,) or (4, 2) = (leg, [x, z]) in the leg plane
(x forward, z up, body frame). Units: rad, rad/s, N*m, A, m, N.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from estimator.kinematics import LegGeometry
from quadenv import kernels
from quadenv.bullet import connect, pybullet
from quadenv.motor import DriverNoise, MotorParams, draw_noise
from quadenv.swing import PDGains

LEG_NAMES: tuple[str, ...] = ("FL", "FR", "HL", "HR")
JOINTS_PER_LEG = 2
CONTROL_RATE_HZ = 1000.0  # one physics step per control tick: the paper's drivers run at ~kHz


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
        self.client.stepSimulation()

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

    Attributes:
        q, dq: encoder state each tick's command was computed from, (T, 4, 2) rad, rad/s.
        commanded_torque: the PD torque asked of the driver, (T, 4, 2) N*m.
        current: true motor current, (T, 4, 2) A.
        measured_current: the driver's noisy reading, (T, 4, 2) A.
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


class Quadruped:
    """The robot body in a ``Scene``, driven in TORQUE_CONTROL through the motor model.

    Args:
        scene: the scene (physics client) to load into.
        base_position: initial base position, m, world frame.
        fixed_base: hang the body in place (no-load data collection).
        motor: actuator constants; noise: driver current-measurement noise.
        rng: random generator for the driver noise (seed it for reproducible runs).
        foot_friction: lateral friction coefficient of the feet.
        mass_scale: factor on every link's mass and inertia (domain randomisation).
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
    ) -> None:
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
    def hip_offsets(self) -> np.ndarray:
        """Hip joint positions in the body frame, (4, 3), m."""
        return np.array([self._joint_in_parent_link(j) for j in self.joint_ids[0::2]])

    def reset_joints(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Teleport the joints to ``q`` (4, 2) rad with velocities ``dq`` (4, 2) rad/s."""
        q = _check_leg_array(q, "q")
        dq = np.zeros((4, 2)) if dq is None else _check_leg_array(dq, "dq")
        for jid, angle, rate in zip(self.joint_ids, q.ravel(), dq.ravel(), strict=True):
            self.client.resetJointState(self.body_id, jid, float(angle), float(rate))

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (4, 2) rad and velocities (4, 2) rad/s, as the encoders report them."""
        states = self.client.getJointStates(self.body_id, self.joint_ids)
        q = np.array([s[0] for s in states]).reshape(4, 2)
        dq = np.array([s[1] for s in states]).reshape(4, 2)
        return q, dq

    def track(self, q_des: np.ndarray, dq_des: np.ndarray, gains: PDGains = PDGains()
              ) -> TrackRecord:
        """Run one PD control tick per row of ``q_des``, ``dq_des`` (T, 4, 2) rad, rad/s.

        The robot's control loop (a single tick is a block of one). Every tick reads the
        encoders, runs the PD law and the motor chain (``kernels.actuate_tick``), applies the
        joint torques, advances the physics by one time step and reads the contacts. The
        driver noise of the block is drawn up front from ``rng`` (``motor.draw_noise``): blocks
        of one draw the same stream as ``motor.measure_current`` tick by tick would; longer
        blocks draw a different one, as reproducible from the seed.
        """
        q_des = np.asarray(q_des, dtype=float)
        dq_des = np.asarray(dq_des, dtype=float)
        if q_des.ndim != 3 or q_des.shape[1:] != (4, 2) or dq_des.shape != q_des.shape:
            raise ValueError(f"q_des and dq_des must be (ticks, 4, 2); got {q_des.shape}, "
                             f"{dq_des.shape}")
        n = q_des.shape[0]
        relative, additive = draw_noise(self.noise, self.rng, q_des.shape)
        q, dq, commanded = np.empty((n, 4, 2)), np.empty((n, 4, 2)), np.empty((n, 4, 2))
        current, measured, applied = np.empty((n, 4, 2)), np.empty((n, 4, 2)), np.empty((n, 4, 2))
        q_flat, dq_flat, applied_flat = q.reshape(n, 8), dq.reshape(n, 8), applied.reshape(n, 8)
        gain_record, motor_record = gains.as_record(), self.motor.as_record()
        cid, body, joints, links = self.client._client, self.body_id, self.joint_ids, self._links
        feet, legs, base, counts = [], [], [], []
        for k in range(n):
            states = pybullet.getJointStates(body, joints, physicsClientId=cid)
            q_flat[k], dq_flat[k], _, _ = zip(*states, strict=True)
            kernels.actuate_tick(k, q, dq, q_des, dq_des, gain_record, self.torque_limit,
                                 motor_record, relative, additive, commanded, current, applied,
                                 measured)
            pybullet.setJointMotorControlArray(body, joints, pybullet.TORQUE_CONTROL,
                                               forces=applied_flat[k].tolist(),
                                               physicsClientId=cid)
            pybullet.stepSimulation(physicsClientId=cid)
            points = pybullet.getContactPoints(bodyA=body, physicsClientId=cid)
            foot, leg, _, touches, _ = _scan_contacts(points, links)
            feet.append(foot)
            legs.append(leg)
            base.append(touches)
            counts.append(len(points))
        return TrackRecord(q=q, dq=dq, commanded_torque=commanded, current=current,
                           measured_current=measured, applied_torque=applied,
                           foot_normal=np.array(feet, dtype=float).reshape(n, 4),
                           leg_normal=np.array(legs, dtype=float).reshape(n, 4),
                           base_contact=np.array(base, dtype=bool),
                           contact_points=np.array(counts, dtype=np.int64))

    def contacts(self, foot_force: bool = False) -> Contacts:
        """The robot's contacts now, from one read of PyBullet's contact points.

        With ``foot_force`` also the total contact force on each foot (see ``Contacts``).
        """
        points = self.client.getContactPoints(bodyA=self.body_id)
        foot, leg, link, base, force = _scan_contacts(points, self._links, foot_force)
        if force is not None:
            force = (force @ self._world_to_body().T)[:, [0, 2]]
        return Contacts(foot_normal=np.array(foot), leg_normal=np.array(leg),
                        link_contact=np.array(link), base_contact=base, points=len(points),
                        foot_force=force)

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Base position (3,) m, roll-pitch-yaw (3,) rad, linear velocity (3,) m/s (world
        frame) and angular velocity (3,) rad/s in the body frame (what a gyro reports)."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body_id)
        lin, ang = self.client.getBaseVelocity(self.body_id)
        rot = np.array(self.client.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return (np.array(pos), np.array(self.client.getEulerFromQuaternion(orn)), np.array(lin),
                rot.T @ np.array(ang))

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


def _scan_contacts(
    points: Sequence[tuple], links: dict[int, tuple[int, bool]], foot_force: bool = False
) -> tuple[list[float], list[float], list[bool], bool, np.ndarray | None]:
    """Sum PyBullet contact points (``getContactPoints(bodyA=robot)``) per leg.

    ``links`` maps a link index to (leg, is the foot). Returns the foot normal force (4,) N,
    the normal force on any link of each leg (4,) N, whether a thigh or shank touches (4,),
    whether the base (link -1) touches and, with ``foot_force``, the total force on each
    foot in the world frame (4, 3) N (else None). Sums run in PyBullet's point order.
    """
    foot, leg, link, base = [0.0] * 4, [0.0] * 4, [False] * 4, False
    force = np.zeros((4, 3)) if foot_force else None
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
            force[i] += point[9] * np.array(point[7])
            force[i] += point[10] * np.array(point[11]) + point[12] * np.array(point[13])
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
