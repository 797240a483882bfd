"""The study's frame strip: a trained policy reacting to a bar it hit.

``collision_strip`` runs a run's final policy on test courses and lists every time a swing
leg really hits a bar (``bar_hits``: in PyBullet, the leg's foot or shank touches a bar's
side; the gait's detected collisions cannot tell, since the policy's channel raises them,
falsely or not) and whether the gait detected it. It draws the first hit the gait
detected (else the first hit): the course replayed, its frames around the hit beside the
leg's true contact force and the policy's commands for it (clearance, and the collision
reflex's lift), step by step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.rollout import episode_steps
from estimator.fileio import save_figure
from studies.common import TERRAIN_ENVS, TEST_SEED_BASE

LEGS = ("FL", "FR", "HL", "HR")
# A point on a bar this far (m) below its top or above its base is on its side.
SIDE_MARGIN = 0.005
# How close (m) a leg link must be to a bar's side to count as touching it.
TOUCH_DISTANCE = 0.002
# A hit is detected if the gait counts a collision on its leg from this many env steps
# before the step that ends touching the bar (the touch can begin within that step) to
# this many after it.
DETECTION_WINDOW = (1, 2)


def course_obstacles(env) -> tuple[list, list[int]]:
    """The course's bars (its "obstacle" boxes) and its PyBullet bodies other than the robot
    and the ground, for ``bar_hits``; both are fixed from a reset to the episode's end."""
    u = env.unwrapped
    client = u.scene.client
    bars = [b for b in u.course.boxes if b.kind == "obstacle"]
    bodies = [client.getBodyUniqueId(i) for i in range(client.getNumBodies())]
    return bars, [b for b in bodies if b not in (u.robot.body_id, u.scene.ground_id)]


def bar_hits(env, obstacles: tuple[list, list[int]] | None = None) -> np.ndarray:
    """(4,) bool: which legs' foot or shank touch the side of a bar now, in PyBullet; the
    top of a bar, where a foot may stand, does not count. ``obstacles``: the episode's
    ``course_obstacles``, read here when not given."""
    u = env.unwrapped
    robot, client = u.robot, u.scene.client
    bars, bodies = course_obstacles(env) if obstacles is None else obstacles
    hits = np.zeros(4, dtype=bool)
    if not bars:
        return hits
    for leg in range(4):
        for link in (robot.foot_ids[leg], robot.shank_ids[leg]):
            for body in bodies:
                for point in client.getClosestPoints(robot.body_id, body, TOUCH_DISTANCE,
                                                     linkIndexA=link):
                    x, _, z = point[6]  # the point on the course body, world frame
                    if any(b.x0 - SIDE_MARGIN <= x <= b.x1 + SIDE_MARGIN
                           and b.base + SIDE_MARGIN < z < b.top - SIDE_MARGIN for b in bars):
                        hits[leg] = True
    return hits


def hit_events(env, policy, seeds: range) -> list[dict]:
    """Every bar hit by a swing leg on courses ``seeds`` (``detect_hits`` of the episode's
    ``bar_hits`` in swing and the gait's collision counts): ``{"seed", "leg", "step",
    "detected_step"}``."""
    events = []
    for seed in seeds:
        episode = episode_steps(env, policy, seed)
        next(episode)
        obstacles = course_obstacles(env)
        touching, counted = [], []
        for _, _, info in episode:
            touching.append(bar_hits(env, obstacles) & info["swing"])
            counted.append(info["collisions"] > 0)
        events += [{"seed": seed, **hit} for hit in detect_hits(np.array(touching, bool),
                                                                 np.array(counted, bool))]
    return events


def detect_hits(touching: np.ndarray, counted: np.ndarray) -> list[dict]:
    """The hits of one episode, in step order. ``touching``, ``counted``: (steps, 4) bool,
    per env step (row 0 is step 1) and leg, a swing leg touching a bar's side at the step's
    end, and the gait counting a collision in it. A hit starts where a leg's touching does:
    ``{"leg", "step", "detected_step"}``, the first step within ``DETECTION_WINDOW`` of
    ``step`` in which the gait counted one on that leg, or None."""
    early, late = DETECTION_WINDOW
    touching, counted = np.asarray(touching, bool).reshape(-1, 4), \
        np.asarray(counted, bool).reshape(-1, 4)
    before = np.vstack([np.zeros((1, 4), dtype=bool), touching[:-1]])
    hits = []
    for row, leg in np.argwhere(touching & ~before):  # row-major: in step order
        first = max(row - early, 0)
        detected = np.flatnonzero(counted[first:row + late + 1, leg])
        hits.append({"leg": int(leg), "step": int(row) + 1,
                     "detected_step": int(first + detected[0]) + 1 if detected.size
                     else None})
    return hits


def capture(env, policy, seed: int, leg: int, hit_step: int, before: int, after: int
            ) -> dict:
    """Replay course ``seed`` (the env and policy are deterministic) and keep the frames
    of steps ``hit_step - before`` to ``hit_step + after`` (fewer at an episode's ends) and
    per step ``(step, applied action, true peak leg forces (4,) N, the gait's collision
    counts (4,))``."""
    frames, trace = [], []
    episode = episode_steps(env, policy, seed)
    next(episode)
    if hit_step - before <= 0:
        frames.append((0, env.render()))
    for step, (action, _, info) in enumerate(episode, start=1):
        if step > hit_step + after:
            break
        if step >= hit_step - before:
            applied = env.unwrapped.applied_action(np.clip(np.asarray(action, float), -1, 1))
            frames.append((step, env.render()))
            trace.append((step, applied, info["true_leg_normal_force"].copy(),
                          info["collisions"].copy()))
    return {"seed": seed, "leg": leg, "hit_step": hit_step, "frames": frames,
            "trace": trace}


def find_collision(env, policy, seeds: range, before: int, after: int) -> dict | None:
    """The bar hit to draw on courses ``seeds``: the first the gait detected, else the
    first (``hit_events``), captured (``capture``) with ``detected_step`` and ``events``,
    every hit found; None if no swing leg hit a bar."""
    events = hit_events(env, policy, seeds)
    if not events:
        return None
    shown = next((e for e in events if e["detected_step"] is not None), events[0])
    found = capture(env, policy, shown["seed"], shown["leg"], shown["step"], before, after)
    return {**found, "detected_step": shown["detected_step"], "events": events}


def collision_strip(run_dir: Path, path: Path, terrain: str = "obstacles",
                    first_seed: int = TEST_SEED_BASE, courses: int = 10, before: int = 2,
                    after: int = 5, which: str | int = "final") -> dict | None:
    """Write the strip of ``run_dir``'s final policy (``which``: another of
    ``agents.policy.policy_files``) to ``path`` (PNG); returns what it shows (course seed,
    leg, step, the step the gait detected it) and how many of the hits on ``courses`` the
    gait detected, or None when no swing leg hit a bar there."""
    from agents.policy import SavedPolicy  # (deferred: SB3 and torch)

    saved = SavedPolicy(run_dir, which)
    env = saved.make_env(TERRAIN_ENVS[terrain], render_mode="rgb_array")
    found = find_collision(env, saved.bind(env), range(first_seed, first_seed + courses),
                           before, after)
    dt = env.unwrapped.dt
    env.close()
    if found is None:
        return None
    detected = found["detected_step"]
    seen = ("the gait did not detect it" if detected is None else
            f"the gait detected a collision at step {detected}")
    draw_strip(found, dt, f"{Path(run_dir).name}: {terrain} course seed {found['seed']}, "
               f"leg {LEGS[found['leg']]} hits a bar in swing at step {found['hit_step']}; "
               f"{seen}", path)
    events = found["events"]
    return {"seed": found["seed"], "leg": LEGS[found["leg"]], "hit_step": found["hit_step"],
            "detected_step": detected, "terrain": terrain, "courses": courses,
            "hits": len(events),
            "hits_detected": sum(e["detected_step"] is not None for e in events)}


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
    steps = np.array([s for s, _, _, _ in trace]) * dt
    ax = fig.add_subplot(grid[1, :])
    ax.plot(steps, [f[leg] for _, _, f, _ in trace], "k.-", label=f"{LEGS[leg]} true contact "
            "force, step peak (N)")
    ax.set_ylabel("N")
    ax.axvline(found["hit_step"] * dt, color="tab:red", ls="--", lw=1, label="bar hit")
    if found["detected_step"] is not None:
        ax.axvline(found["detected_step"] * dt, color="tab:orange", ls=":", lw=1.5,
                   label="gait's collision (the policy's channel)")
    twin = ax.twinx()
    twin.plot(steps, [a[3 * leg] for _, a, _, _ in trace], "tab:blue", marker="o",
              label=f"{LEGS[leg]} clearance action")
    twin.plot(steps, [a[12 + 4 * leg] for _, a, _, _ in trace], "tab:green", marker="s",
              label=f"{LEGS[leg]} collision-lift action")
    twin.set_ylim(-1.05, 1.05)
    twin.set_ylabel("action in [-1, 1]")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper left")
    ax.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
