"""A small example robot log, made with the simulator, in the estimator's CSV log format.

``quadimpact-example-log --out estimator/data/example_log.csv [--seconds 1.0 --seed 0]``

The robot hangs with a fixed base (no ground in reach) and every leg swings its foot back and
forth along ``SwingTrajectory`` paths (Bezier + minimum-jerk timing), tracked by the 1 kHz PD
controller through the motor model. One static box stands under the front-left foot's
forward end point, a little higher than the swing expects: the FL foot lands on it at the end
of its first forward swing, is pushed onto it while the leg holds, and lifts off on the way
back. The other legs never touch anything.

Every control tick is one row (the estimator needs the control rate): ``time`` (s), the encoder
angles and velocities the tick's command was computed from (``L_theta_*``, ``L_omega_*``), the
driver's noisy current reading (``L_current_*``, A), and, for the docs and tests only, the
foot's ground-truth normal force from PyBullet for the tick's physics step
(``L_true_normal_force``, N), which the log reader ignores. Values are rounded to 6
significant digits; the run is seeded (driver noise) and PyBullet is deterministic.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.fileio import atomic_path
from estimator.kinematics import LegGeometry
from quadenv.robot import LEG_NAMES, Quadruped, Scene
from quadenv.swing import SwingTrajectory, joint_targets

HANG_HEIGHT = 1.0  # m: the feet reach at most 0.5 m below the hips, the ground is not added
JOINTS = ("hip", "knee")


@dataclass(frozen=True)
class LegCycle:
    """Foot motion of one leg (hip frame, m; times s): after ``delay`` at rest at ``start``,
    repeat [swing start -> end, hold, swing end -> start, hold]."""

    start: tuple[float, float]
    end: tuple[float, float]
    clearance: float = 0.06
    swing: float = 0.30
    hold: float = 0.12
    delay: float = 0.0

    def foot(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired foot position (m), velocity (m/s), acceleration (m/s^2) at time ``t``."""
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        rest = (np.zeros(2), np.zeros(2))
        t = t - self.delay
        if t < 0:
            return (a, *rest)
        t = t % (2 * (self.swing + self.hold))
        if t < self.swing:
            return SwingTrajectory(a, b, self.clearance, self.swing).foot(t)
        t -= self.swing
        if t < self.hold:
            return (b, *rest)
        t -= self.hold
        if t < self.swing:
            return SwingTrajectory(b, a, self.clearance, self.swing).foot(t)
        return (a, *rest)

    def targets(self, t: float, geometry: LegGeometry) -> tuple[np.ndarray, np.ndarray]:
        q, dq, _ = joint_targets(*self.foot(t), geometry)
        return q, dq


# FL's forward end point is 1 cm inside the box: the foot lands on its top and presses on it.
CYCLES: tuple[LegCycle, ...] = (
    LegCycle(start=(-0.08, -0.40), end=(0.10, -0.40)),  # FL: hits the box
    LegCycle(start=(-0.06, -0.38), end=(0.10, -0.40), delay=0.10, clearance=0.05),  # FR
    LegCycle(start=(0.08, -0.40), end=(-0.10, -0.38), delay=0.05, swing=0.35),  # HL
    LegCycle(start=(-0.10, -0.36), end=(0.08, -0.40), delay=0.20, clearance=0.08),  # HR
)
OBSTACLE_LEG = 0  # FL
LOG_RATE_HZ = 1000.0  # a real driver's kHz loop (the shipped example log's rate, not the env's)
BOX_TOP = -0.41  # m, hip frame of the obstacle leg: the foot sphere (r 0.02) stops at -0.39
BOX_X = (0.0, 0.20)  # m, hip frame: the box spans the end of FL's forward swing


def generate(seconds: float = 1.0, seed: int = 0) -> dict[str, np.ndarray]:
    """Simulate the hung robot; returns log columns name -> (ticks,) arrays."""
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    n_ticks = int(round(seconds * LOG_RATE_HZ))
    with Scene(time_step=1.0 / LOG_RATE_HZ) as scene:
        robot = Quadruped(
            scene,
            np.random.default_rng(seed),
            base_position=(0.0, 0.0, HANG_HEIGHT),
            fixed_base=True,
        )
        hip = robot.hip_offsets[OBSTACLE_LEG]
        half = np.array([(BOX_X[1] - BOX_X[0]) / 2, 0.04, 0.05])
        centre = [hip[0] + BOX_X[0] + half[0], hip[1], HANG_HEIGHT + BOX_TOP - half[2]]
        scene.add_box(np.array(centre), half)
        geometry, dt = robot.geometry, scene.time_step
        q0 = np.stack([c.targets(0.0, geometry)[0] for c in CYCLES])
        robot.reset_joints(q0)
        names = ["q", "dq", "current", "normal"]
        out = {name: np.empty((n_ticks, 4, 2) if name != "normal" else (n_ticks, 4))
               for name in names}
        for k in range(n_ticks):
            targets = [c.targets(k * dt, geometry) for c in CYCLES]
            record = robot.track(  # a block of one tick
                np.stack([t[0] for t in targets])[None], np.stack([t[1] for t in targets])[None]
            )
            out["q"][k], out["dq"][k] = record.q[0], record.dq[0]
            out["current"][k] = record.measured_current[0]
            out["normal"][k] = record.foot_normal[0]
    columns: dict[str, np.ndarray] = {"time": np.arange(n_ticks) * dt}
    for i, leg in enumerate(LEG_NAMES):
        for j, joint in enumerate(JOINTS):
            columns[f"{leg}_theta_{joint}"] = out["q"][:, i, j]
        for j, joint in enumerate(JOINTS):
            columns[f"{leg}_omega_{joint}"] = out["dq"][:, i, j]
        for j, joint in enumerate(JOINTS):
            columns[f"{leg}_current_{joint}"] = out["current"][:, i, j]
        columns[f"{leg}_true_normal_force"] = out["normal"][:, i]
    return columns


def write_log(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write the columns as CSV (time in ms resolution, the rest to 6 significant digits)."""
    names = list(columns)
    cells = [np.char.mod("%.3f", columns["time"])]
    cells += [np.char.mod("%.6g", columns[n] + 0.0) for n in names[1:]]
    lines = [",".join(names)] + [",".join(row) for row in zip(*cells, strict=True)]
    with atomic_path(path, suffix=".csv") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("estimator/data/example_log.csv"))
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated time, s")
    parser.add_argument("--seed", type=int, default=0, help="driver-noise seed")
    args = parser.parse_args(argv)
    columns = generate(args.seconds, args.seed)
    write_log(columns, args.out)
    leg = LEG_NAMES[OBSTACLE_LEG]
    contact = columns[f"{leg}_true_normal_force"] > 1.0
    print(
        f"wrote {args.out}: {len(columns['time'])} rows, {leg} foot on the box for "
        f"{contact.sum()} ticks (max normal force "
        f"{columns[f'{leg}_true_normal_force'].max():.1f} N)"
    )


if __name__ == "__main__":
    main()
