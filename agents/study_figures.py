"""The study's frame strip: a trained policy reacting to an obstacle it hit.

``collision_strip`` runs a run's final policy on test courses until a swing leg collides
(the event gait's ``collisions`` count), then draws the frames around that step beside the
leg's true contact force and the policy's commands for it (clearance, and the collision
reflex's lift), step by step.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np

from agents.rollout import TEST_SEED_BASE, episode_steps
from estimator.fileio import atomic_path

LEGS = ("FL", "FR", "HL", "HR")


def find_collision(env, policy, seeds: range, before: int, after: int) -> dict | None:
    """The first collision on courses ``seeds``: its frames (``before`` steps before it to
    ``after`` after), and per step the colliding leg's true peak force (N) and the
    clearance and lift actions the gait ran (a residual policy's with its base action);
    None if no course has one."""
    for seed in seeds:
        episode = episode_steps(env, policy, seed)
        next(episode)
        frames = deque([(0, env.render())], maxlen=before + 1)
        history = deque(maxlen=before + 1)
        hit, kept = None, []
        for step, (action, _, info) in enumerate(episode, start=1):
            applied = env.unwrapped.applied_action(np.clip(np.asarray(action, float), -1, 1))
            record = (step, applied, info["true_leg_normal_force"].copy())
            if hit is None:
                frames.append((step, env.render()))
                history.append(record)
                if info["collisions"].any():
                    hit, hit_step = int(np.argmax(info["collisions"])), step
                    kept, trace = list(frames), list(history)
            elif len(kept) < before + 1 + after:
                kept.append((step, env.render()))
                trace.append(record)
            if hit is not None and len(kept) >= before + 1 + after:
                break
        if hit is not None:
            return {"seed": seed, "leg": hit, "frames": kept, "trace": trace,
                    "hit_step": hit_step}
    return None


def collision_strip(run_dir: Path, path: Path, terrain: str = "obstacles",
                    first_seed: int = TEST_SEED_BASE, courses: int = 20, before: int = 2,
                    after: int = 5) -> dict | None:
    """Write the strip of ``run_dir``'s final policy to ``path`` (PNG); returns what it
    shows (course seed, leg, step), or None when no collision happened on ``courses``."""
    from agents.policy import SavedPolicy
    from agents.study import TERRAIN_ENVS

    saved = SavedPolicy(run_dir, "final")
    env = saved.make_env(TERRAIN_ENVS[terrain], render_mode="rgb_array")
    found = find_collision(env, saved.bind(env), range(first_seed, first_seed + courses),
                           before, after)
    dt = env.unwrapped.dt
    env.close()
    if found is None:
        return None
    draw_strip(found, dt, f"{Path(run_dir).name}: {terrain} course seed {found['seed']}, "
               f"leg {LEGS[found['leg']]} hits an obstacle in swing", path)
    return {"seed": found["seed"], "leg": LEGS[found["leg"]], "hit_step": found["hit_step"],
            "terrain": terrain}


def draw_strip(found: dict, dt: float, title: str, path: Path) -> None:
    """``find_collision``'s result as a PNG at ``path``; ``dt`` is the env step (s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    leg, frames, trace = found["leg"], found["frames"], found["trace"]
    fig = plt.figure(figsize=(2.0 * len(frames), 4.2))
    grid = fig.add_gridspec(2, len(frames), height_ratios=(1.3, 1.0))
    for i, (step, image) in enumerate(frames):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(image)
        mark = " (hit)" if step == found["hit_step"] else ""
        ax.set_title(f"t = {step * dt:.3f} s{mark}", fontsize=8,
                     color="tab:red" if mark else "black")
        ax.axis("off")
    steps = np.array([s for s, _, _ in trace]) * dt
    ax = fig.add_subplot(grid[1, :])
    ax.plot(steps, [f[leg] for _, _, f in trace], "k.-", label=f"{LEGS[leg]} true contact "
            "force, step peak (N)")
    ax.set_ylabel("N")
    ax.axvline(found["hit_step"] * dt, color="tab:red", ls="--", lw=1)
    twin = ax.twinx()
    twin.plot(steps, [a[3 * leg] for _, a, _ in trace], "tab:blue", marker="o",
              label=f"{LEGS[leg]} clearance action")
    twin.plot(steps, [a[12 + 4 * leg] for _, a, _ in trace], "tab:green", marker="s",
              label=f"{LEGS[leg]} collision-lift action")
    twin.set_ylim(-1.05, 1.05)
    twin.set_ylabel("action in [-1, 1]")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper left")
    ax.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(Path(path), suffix=".png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
