"""No-load data from the walking robot: swing-leg ticks far from any contact.

``quadimpact-collect-walking --out data/walking.npz --episodes 40 --seed 0``

A hung robot never shows what loads a swing leg on a walking one: the body's acceleration
and rotation, swings re-planned every policy step, extreme actions. This collector runs the
env (``QuadImpactEnv``, default sensors) with random and extreme actions on every terrain
and records every tick of every episode, whole in time, with what the robot's software sees
(encoder readings, the driver's current reading, the IMU's per-leg features). The
simulator's contact state is used for one thing only: ``usable`` marks the (tick, leg)
samples with no contact on any link of that leg within ``margin_ticks`` on either side (and
valid sensor samples), the no-load samples that may train and calibrate the torque model.
It never reaches the estimator.

On a real robot the same data comes from mid-swing windows (the middle of each commanded
swing, away from liftoff and touchdown) on flat, open ground, where a foot cannot touch
anything; a contact switch or a force plate, if one is at hand, checks the windows.

Action modes, drawn per episode: ``random`` (uniform in the box, every policy step, as an
untrained policy acts), ``held`` (uniform, held for 5-40 steps), ``corners`` (a corner of
the box per leg, re-drawn every 5-40 steps: the action extremes), ``zero`` (the nominal
gait).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from estimator.body import leg_body_features
from estimator.dataset import NoLoadDataset, accel_window_at, save_dataset, window_acceleration
from quadenv.env import QuadImpactEnv, step_rates
from quadenv.robot import CONTROL_RATE_HZ, LEG_NAMES, TrackRecord
from quadenv.terrain import TERRAIN_KINDS

ACTION_MODES = ("random", "held", "corners", "zero")


@dataclass(frozen=True)
class WalkingConfig:
    """What the walking collector runs; ``mode_weights`` in the order of ``ACTION_MODES``."""

    episodes: int = 40
    seed: int = 0
    max_steps: int = 200  # policy steps per episode (5 s at 40 Hz)
    terrains: tuple[str, ...] = TERRAIN_KINDS
    mode_weights: tuple[float, ...] = (0.4, 0.25, 0.25, 0.1)
    margin_ticks: int = 15  # no contact on the leg within this many ticks either side
    control_hz: float = CONTROL_RATE_HZ  # the env's control (= physics) rate

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.max_steps < 1 or self.margin_ticks < 0:
            raise ValueError("need episodes >= 1, max_steps >= 1, margin_ticks >= 0")
        if not 100.0 <= self.control_hz <= 2000.0:
            raise ValueError(f"control_hz must be in [100, 2000] Hz, got {self.control_hz}")

    @property
    def accel_window(self) -> int:
        """``ACCEL_WINDOW`` ticks at 1 kHz, as ticks at ``control_hz`` (the same span)."""
        return accel_window_at(self.control_hz)
        unknown = set(self.terrains) - set(TERRAIN_KINDS)
        if unknown:
            raise ValueError(f"unknown terrains {sorted(unknown)}; choose from {TERRAIN_KINDS}")
        if len(self.mode_weights) != len(ACTION_MODES) or abs(sum(self.mode_weights) - 1) > 1e-9:
            raise ValueError(f"mode_weights must be {len(ACTION_MODES)} weights summing to 1")


class _Actions:
    """One episode's action source."""

    def __init__(self, mode: str, rng: np.random.Generator, size: int) -> None:
        self.mode, self.rng, self.size = mode, rng, size
        self.left, self.action = 0, np.zeros(size)

    def __call__(self) -> np.ndarray:
        if self.mode == "zero":
            return self.action
        if self.mode == "random":
            return self.rng.uniform(-1.0, 1.0, self.size)
        if self.left <= 0:
            self.left = int(self.rng.integers(5, 41))
            self.action = (self.rng.uniform(-1.0, 1.0, self.size) if self.mode == "held"
                           else self.rng.choice([-1.0, 1.0], self.size))
        self.left -= 1
        return self.action


def free_of_contact(contact: np.ndarray, margin: int) -> np.ndarray:
    """(ticks, legs) bool: no contact on the leg within ``margin`` ticks either side."""
    ticks = contact.shape[0]
    near = np.zeros_like(contact)
    for shift in range(-margin, margin + 1):
        lo, hi = max(0, shift), min(ticks, ticks + shift)
        near[lo - shift:hi - shift] |= contact[lo:hi]
    return ~near


def _episode(env: QuadImpactEnv, seed: int, actions: _Actions, config: WalkingConfig):
    """One episode's per-tick arrays (whole in time)."""
    env.reset(seed=seed)
    robot = env.unwrapped.robot
    hips = robot.hip_offsets
    blocks = [env.last_block[0]]
    for _ in range(config.max_steps):
        _, _, terminated, truncated, _ = env.step(actions())
        blocks.append(env.last_block[0])
        if terminated or truncated:
            break
    track = TrackRecord.concatenate(blocks)
    dt = 1.0 / config.control_hz
    ddq = window_acceleration(track.dq, config.accel_window, dt)
    body = leg_body_features(track.imu_gyro, track.imu_accel, hips, dt)
    valid = track.sample_valid.all(axis=-1)
    for lag in range(1, config.accel_window + 1):  # ddq needs this tick's and the window's
        valid[lag:] &= valid[:-lag]
    usable = free_of_contact(track.leg_normal > 0.0, config.margin_ticks) & valid
    usable[0] = False
    return track, ddq, body, usable


def collect_walking(config: WalkingConfig, progress: bool = False) -> NoLoadDataset:
    """Run ``config.episodes`` episodes and return them as one no-load dataset."""
    rng = np.random.default_rng(config.seed)
    parts, start, hips = [], time.perf_counter(), None
    rates = step_rates(config.control_hz)
    envs = {terrain: QuadImpactEnv(terrain=terrain, channel="none", **rates)
            for terrain in config.terrains}
    try:
        for episode in range(config.episodes):
            terrain = config.terrains[episode % len(config.terrains)]
            mode = str(rng.choice(ACTION_MODES, p=config.mode_weights))
            actions = _Actions(mode, np.random.default_rng(rng.integers(2**63)),
                               envs[terrain].action_space.shape[0])
            track, ddq, body, usable = _episode(envs[terrain], int(rng.integers(2**31)),
                                                actions, config)
            parts.append((track, ddq, body, usable, episode, mode))
            hips = envs[terrain].unwrapped.robot.hip_offsets
            if progress:
                print(f"  episode {episode + 1}/{config.episodes} ({terrain}, {mode}): "
                      f"{len(ddq)} ticks, {usable.mean():.0%} usable", flush=True)
    finally:
        for env in envs.values():
            env.close()
    torque_per_amp = envs[config.terrains[0]].physics.motor.torque_per_amp
    arrays = {
        "q": np.concatenate([p[0].q for p in parts]),
        "dq": np.concatenate([p[0].dq for p in parts]),
        "ddq": np.concatenate([p[1] for p in parts]),
        "commanded_torque": np.concatenate([p[0].commanded_torque for p in parts]),
        "current": np.concatenate([p[0].current for p in parts]),
        "measured_current": np.concatenate([p[0].measured_current for p in parts]),
    }
    arrays["measured_torque"] = arrays["measured_current"] * torque_per_amp
    segment = np.concatenate([np.full((len(p[1]), len(LEG_NAMES)), p[4]) for p in parts])
    kind = np.concatenate([np.full((len(p[1]), len(LEG_NAMES)), p[5], dtype="U10")
                           for p in parts])
    env = envs[config.terrains[0]]
    metadata = json.loads(json.dumps({
        "kind": "walking",
        "config": {**asdict(config), "record_stride": 1},
        "motor": asdict(env.physics.motor),
        "noise": asdict(env.physics.noise),
        "sensors": asdict(env.sensors) if getattr(env, "sensors", None) else None,
        "geometry": {"link1": env.gait.geometry.link1, "link2": env.gait.geometry.link2},
        "hip_offsets": hips.tolist(),
        "control_rate_hz": config.control_hz,
        "accel_window": config.accel_window,
        "legs": list(LEG_NAMES),
        "wall_time_s": time.perf_counter() - start,
    }))
    return NoLoadDataset(arrays=arrays, segment=segment, kind=kind, metadata=metadata,
                         body=np.concatenate([p[2] for p in parts]),
                         usable=np.concatenate([p[3] for p in parts]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("data/walking.npz"))
    parser.add_argument("--episodes", type=int, default=WalkingConfig.episodes)
    parser.add_argument("--max-steps", type=int, default=WalkingConfig.max_steps)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--control-hz", type=float, default=CONTROL_RATE_HZ,
                        help="the env's control (= physics) rate, Hz")
    args = parser.parse_args(argv)
    config = WalkingConfig(episodes=args.episodes, max_steps=args.max_steps, seed=args.seed,
                           control_hz=args.control_hz)
    dataset = collect_walking(config, progress=True)
    save_dataset(dataset, args.out)
    print(f"wrote {args.out}: {dataset.n_ticks} ticks x 4 legs, "
          f"{int(dataset.usable.sum())} usable no-load samples, "
          f"{dataset.metadata['wall_time_s']:.0f} s wall time")


if __name__ == "__main__":
    main()
