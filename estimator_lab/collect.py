"""No-load data collection: the robot hung in the air, legs driven across the workspace.

``quadimpact-collect --out data/noload.npz --seconds 120 --seed 0``

Every leg runs its own random sequence of segments, each tracked by the PD controller at the
control rate (``--control-hz``, default the envs'):

* swings: Bezier A -> B with a clearance height and a minimum-jerk timing (the gait's swing),
* strokes: straight lines back (a stance stroke in the air),
* excitation: minimum-jerk joint-space moves to random joint targets (covers the workspace),
* holds: the leg at rest (gravity and friction only).

The base is fixed 1.5 m above a ground plane, far out of the legs' reach, and the collector
asserts that PyBullet reports zero contact points on every tick. Samples are saved per tick
and leg with a segment id, so a trainer can split by trajectory rather than by sample.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from estimator.body import BodyFeatureStream
from estimator.dataset import NoLoadDataset, accel_window_at, save_dataset
from estimator.kinematics import LegGeometry, forward_kinematics, inverse_kinematics
from quadenv.motor import DriverNoise, MotorParams, current_to_torque
from quadenv.robot import CONTROL_RATE_HZ, LEG_NAMES, Quadruped, Scene, urdf_path
from quadenv.sensors import SensorParams
from quadenv.swing import PDGains, SwingTrajectory, joint_targets, minimum_jerk_phase

HANG_HEIGHT = 1.5  # m; feet reach at most 0.5 m below the hips
ROBOT_SENSORS = SensorParams()  # the env's default sensors: what the robot reads


@dataclass(frozen=True)
class Workspace:
    """The foot region (hip frame, m) that swings and targets are drawn from."""

    x_range: tuple[float, float] = (-0.22, 0.22)
    z_range: tuple[float, float] = (-0.47, -0.24)
    min_reach: float = 0.15
    max_reach: float = 0.48

    def contains(self, foot: np.ndarray) -> np.ndarray:
        r = np.hypot(foot[..., 0], foot[..., 1])
        return (
            (self.x_range[0] <= foot[..., 0])
            & (foot[..., 0] <= self.x_range[1])
            & (self.z_range[0] <= foot[..., 1])
            & (foot[..., 1] <= self.z_range[1])
            & (self.min_reach <= r)
            & (r <= self.max_reach)
        )

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        while True:
            p = np.array([rng.uniform(*self.x_range), rng.uniform(*self.z_range)])
            if self.contains(p):
                return p


@dataclass(frozen=True)
class CollectionConfig:
    """What the collector draws. Durations in s, lengths in m, probabilities sum to 1."""

    seconds: float = 120.0
    seed: int = 0
    swing_length: tuple[float, float] = (0.04, 0.30)
    swing_clearance: tuple[float, float] = (0.01, 0.12)
    swing_duration: tuple[float, float] = (0.25, 0.8)
    excitation_duration: tuple[float, float] = (0.2, 1.0)
    excitation_max_speed: float = 8.0  # rad/s; swings may reach 1.5x this
    hold_duration: tuple[float, float] = (0.02, 0.2)
    p_swing: float = 0.45
    p_stroke: float = 0.25
    p_excitation: float = 0.22
    p_hold: float = 0.08
    record_stride: int = 1  # keep every n-th tick

    def __post_init__(self) -> None:
        if self.seconds <= 0:
            raise ValueError(f"seconds must be > 0, got {self.seconds}")
        total = self.p_swing + self.p_stroke + self.p_excitation + self.p_hold
        if abs(total - 1.0) > 1e-9:
            raise ValueError(f"segment probabilities must sum to 1, got {total}")


class _JointMove:
    """Minimum-jerk move in joint space from q0 to q1 over ``duration`` s."""

    def __init__(self, q0: np.ndarray, q1: np.ndarray, duration: float) -> None:
        self.q0, self.q1, self.duration = q0, q1, duration

    def targets(self, t: float, geometry: LegGeometry):
        s, ds, dds = minimum_jerk_phase(t, self.duration)
        delta = self.q1 - self.q0
        return self.q0 + s * delta, ds * delta, dds * delta


class _FootMove:
    """A foot-space trajectory (swing or straight stroke) tracked through IK."""

    def __init__(self, trajectory: SwingTrajectory) -> None:
        self.trajectory = trajectory
        self.duration = trajectory.duration

    def targets(self, t: float, geometry: LegGeometry):
        return joint_targets(*self.trajectory.foot(t), geometry)


class LegProgram:
    """An endless random sequence of segments for one leg."""

    def __init__(
        self,
        config: CollectionConfig,
        workspace: Workspace,
        geometry: LegGeometry,
        joint_lower: np.ndarray,
        joint_upper: np.ndarray,
        rng: np.random.Generator,
        start_foot: np.ndarray,
    ) -> None:
        self.config, self.workspace, self.geometry, self.rng = config, workspace, geometry, rng
        self.lower, self.upper = joint_lower, joint_upper
        self.q_start = inverse_kinematics(start_foot, geometry)
        self.q_end = self.q_start
        self.segment_id = -1
        self.kind = "hold"
        self._new_segment()

    def _new_segment(self) -> None:
        cfg, rng = self.config, self.rng
        self.segment_id += 1
        self.t = 0.0
        start_q = self.q_end
        start_foot = forward_kinematics(start_q, self.geometry)
        if not self.workspace.contains(start_foot):
            kind = "excitation"  # come back into the workspace first
        else:
            kind = rng.choice(
                ["swing", "stroke", "excitation", "hold"],
                p=[cfg.p_swing, cfg.p_stroke, cfg.p_excitation, cfg.p_hold],
            )
        self.kind = str(kind)
        traj = self._feasible_swing(start_foot, kind) if kind in ("swing", "stroke") else None
        if traj is None and kind in ("swing", "stroke"):
            kind = self.kind = "excitation"
        if traj is not None:
            self.move = _FootMove(traj)
            self.q_end = inverse_kinematics(traj.end, self.geometry)
        elif kind == "excitation":
            target = inverse_kinematics(self.workspace.sample(rng), self.geometry)
            # Spread past the workspace in joint space, but stay inside the joint limits.
            target = target + rng.normal(0.0, 0.15, 2)
            target = np.clip(target, self.lower + 0.1, self.upper - 0.1)
            # Minimum-jerk peak speed is 1.875 * distance / duration: keep it under the cap.
            slowest = 1.875 * np.max(np.abs(target - start_q)) / cfg.excitation_max_speed
            duration = max(rng.uniform(*cfg.excitation_duration), slowest)
            self.move = _JointMove(start_q, target, duration)
            self.q_end = target
        else:
            self.move = _JointMove(start_q, start_q, rng.uniform(*cfg.hold_duration))
            self.q_end = start_q

    def _feasible_swing(self, start: np.ndarray, kind: str) -> SwingTrajectory | None:
        """A random swing (or straight stroke) whose whole path stays reachable, inside the
        joint limits (with margin) and under the joint speed cap; None if none is found."""
        cfg, rng = self.config, self.rng
        for _ in range(50):
            length = rng.uniform(*cfg.swing_length)
            heading = rng.normal(0.0, 0.35) + (0.0 if rng.random() < 0.5 else np.pi)
            end = start + length * np.array([np.cos(heading), np.sin(heading)])
            if not self.workspace.contains(end):
                continue
            clearance = rng.uniform(*cfg.swing_clearance) if kind == "swing" else 0.0
            traj = SwingTrajectory(start, end, clearance, rng.uniform(*cfg.swing_duration))
            if self._path_ok(traj):
                return traj
        return None

    def _path_ok(self, traj: SwingTrajectory, margin: float = 0.08) -> bool:
        times = np.linspace(0.0, traj.duration, 41)
        foot, vel, acc = traj.foot(times[:, None])
        r = np.hypot(foot[:, 0], foot[:, 1])
        if np.any(r < self.workspace.min_reach) or np.any(r > self.workspace.max_reach):
            return False
        q, dq, _ = joint_targets(foot, vel, acc, self.geometry)
        inside = np.all((q > self.lower + margin) & (q < self.upper - margin))
        return bool(inside and np.max(np.abs(dq)) <= self.config.excitation_max_speed * 1.5)

    def targets(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (q, dq, ddq) for the current tick, then advance by ``dt``."""
        if self.t > self.move.duration:
            self._new_segment()
        out = self.move.targets(self.t, self.geometry)
        self.t += dt
        return out


def collect(
    config: CollectionConfig,
    motor: MotorParams | None = None,
    noise: DriverNoise | None = None,
    gains: PDGains = PDGains(),
    workspace: Workspace = Workspace(),
    progress: bool = False,
    hang_height: float = HANG_HEIGHT,
    sensors: SensorParams | None = ROBOT_SENSORS,
    accel_window: int | None = None,
    control_hz: float = CONTROL_RATE_HZ,
) -> NoLoadDataset:
    """Run the hung robot for ``config.seconds`` of simulated time and return the samples.

    ``hang_height`` (m) is the fixed base height above the ground plane; the collector raises
    RuntimeError on the first tick PyBullet reports any contact point. ``sensors``: the
    robot's sensors (default: the env's), whose readings are the samples; None: exact.
    ``ddq`` is differenced over ``accel_window`` ticks (``estimator.dataset``'s
    ``window_acceleration``; None: ``ACCEL_WINDOW``'s 4 ms at the rate; the shipped
    ``paper`` and ``extended`` models were trained with 1). ``control_hz``: the control
    (= physics) rate, Hz, the env's default unless told.
    """
    if not 100.0 <= control_hz <= 2000.0:
        raise ValueError(f"control_hz must be in [100, 2000] Hz, got {control_hz}")
    if accel_window is None:
        accel_window = accel_window_at(control_hz)
    rng = np.random.default_rng(config.seed)
    motor = motor if motor is not None else MotorParams()
    noise = noise if noise is not None else DriverNoise()
    n_ticks = int(round(config.seconds * control_hz))
    with Scene(time_step=1.0 / control_hz) as scene:
        scene.add_ground()
        robot = Quadruped(
            scene,
            np.random.default_rng(rng.integers(2**63)),
            base_position=(0.0, 0.0, hang_height),
            fixed_base=True,
            motor=motor,
            noise=noise,
            sensors=sensors,
        )
        dt = scene.time_step
        programs = [
            LegProgram(
                config, workspace, robot.geometry, robot.joint_lower[i], robot.joint_upper[i],
                np.random.default_rng(rng.integers(2**63)), workspace.sample(rng),
            )
            for i in range(len(LEG_NAMES))
        ]
        robot.reset_joints(np.stack([p.q_start for p in programs]))
        n_keep = (n_ticks + config.record_stride - 1) // config.record_stride
        arrays = {
            name: np.empty((n_keep, 4, 2))
            for name in ("q", "dq", "ddq", "q_des", "dq_des", "ddq_des", "commanded_torque",
                         "current", "measured_current", "measured_torque")
        }
        body = np.empty((n_keep, 4, 4))
        body_stream = BodyFeatureStream(robot.hip_offsets, dt)
        segment = np.empty((n_keep, 4), dtype=np.int64)
        kinds = np.empty((n_keep, 4), dtype="U10")
        start = time.perf_counter()
        recent_dq: list[np.ndarray] = []  # the last accel_window rates, oldest first
        for tick in range(n_ticks):
            des = [p.targets(dt) for p in programs]
            q_des = np.stack([d[0] for d in des])
            dq_des = np.stack([d[1] for d in des])
            # A block of one tick: the driver noise is drawn tick by tick.
            record = robot.track(q_des[None], dq_des[None], gains)
            if record.contact_points[0]:
                raise RuntimeError(
                    f"tick {tick}: PyBullet reports {record.contact_points[0]} contact points on "
                    "the hung robot; the no-load data would be corrupted (raise hang_height)"
                )
            q, dq = record.q[0], record.dq[0]
            # The hung body's IMU: at rest up to the sensor's noise and bias.
            features = body_stream(record.imu_gyro, record.imu_accel)[0]
            # Backward-difference acceleration: what a controller knows at this tick.
            ddq = (dq - recent_dq[0]) / (len(recent_dq) * dt) if recent_dq else np.zeros((4, 2))
            recent_dq = (recent_dq + [dq])[-accel_window:]
            if tick % config.record_stride:
                continue
            k = tick // config.record_stride
            arrays["q"][k], arrays["dq"][k], arrays["ddq"][k] = q, dq, ddq
            body[k] = features
            arrays["q_des"][k], arrays["dq_des"][k] = q_des, dq_des
            arrays["ddq_des"][k] = np.stack([d[2] for d in des])
            arrays["commanded_torque"][k] = record.commanded_torque[0]
            arrays["current"][k] = record.current[0]
            arrays["measured_current"][k] = record.measured_current[0]
            arrays["measured_torque"][k] = current_to_torque(record.measured_current[0], motor)
            segment[k] = [p.segment_id for p in programs]
            kinds[k] = [p.kind for p in programs]
            if progress and tick and tick % 20000 == 0:
                rate = tick / (time.perf_counter() - start)
                print(f"  {tick}/{n_ticks} ticks ({rate:.0f} ticks/s)", flush=True)
        metadata = {
            "kind": "no-load",
            "config": asdict(config),
            "motor": asdict(motor),
            "noise": asdict(noise),
            "sensors": None if sensors is None else asdict(sensors),
            "gains": asdict(gains),
            "workspace": asdict(workspace),
            "geometry": asdict(robot.geometry),
            "hip_offsets": robot.hip_offsets.tolist(),
            "control_rate_hz": control_hz,
            "accel_window": accel_window,
            "hang_height_m": hang_height,
            "urdf_sha256": hashlib.sha256(urdf_path().read_bytes()).hexdigest(),
            "legs": list(LEG_NAMES),
            "contact_points_seen": 0,
            "wall_time_s": time.perf_counter() - start,
        }
    # Round-trip through JSON so in-memory metadata equals what a saved file reads back.
    metadata = json.loads(json.dumps(metadata))
    return NoLoadDataset(arrays=arrays, segment=segment, kind=kinds, metadata=metadata,
                         body=body)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("data/noload.npz"))
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated time, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--swings-only", action="store_true",
        help="only swings and strokes (the held-out profile: no joint-space excitation)",
    )
    parser.add_argument(
        "--wide", action="store_true",
        help="swings over the env's whole action range (0.15 s and up, clearance to 0.18 m)",
    )
    parser.add_argument("--accel-window", type=int, default=None,
                        help="ticks ddq is differenced over (default: 4 ms at the rate; the "
                             "shipped extended model: 1)")
    parser.add_argument("--control-hz", type=float, default=CONTROL_RATE_HZ,
                        help="control (= physics) rate, Hz (default: the env's)")
    parser.add_argument("--noise", choices=["uniform_relative", "gaussian", "none"],
                        default="uniform_relative")
    parser.add_argument("--noise-level", type=float, default=0.10,
                        help="relative level (uniform_relative) or std in A (gaussian)")
    args = parser.parse_args(argv)
    config = CollectionConfig(seconds=args.seconds, seed=args.seed)
    if args.wide:
        config = wide_range(config)
    if args.swings_only:
        config = swings_only(config)
    noise = DriverNoise(kind=args.noise, level=args.noise_level)
    dataset = collect(config, noise=noise, progress=True, accel_window=args.accel_window,
                      control_hz=args.control_hz)
    save_dataset(dataset, args.out)
    print(
        f"wrote {args.out}: {dataset.n_samples} samples ({dataset.n_ticks} ticks x 4 legs), "
        f"{dataset.metadata['wall_time_s']:.1f} s wall time, 0 contact points"
    )


def wide_range(config: CollectionConfig) -> CollectionConfig:
    """Swings over the env's whole action range: the trot's 0.2 s swings re-planned faster
    by the policy (from 0.15 s), clearance to 0.18 m (the action's 0.16 m plus a touchdown
    offset), steps to 0.30 m."""
    return CollectionConfig(**{**asdict(config), "swing_duration": (0.15, 0.8),
                               "swing_clearance": (0.01, 0.18),
                               "swing_length": (0.04, 0.30)})


def swings_only(config: CollectionConfig) -> CollectionConfig:
    """The held-out profile: the same swing ranges, no joint-space excitation or holds."""
    return CollectionConfig(
        **{**asdict(config), "p_swing": 0.6, "p_stroke": 0.4, "p_excitation": 0.0, "p_hold": 0.0}
    )


if __name__ == "__main__":
    main()
