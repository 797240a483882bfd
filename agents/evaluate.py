"""Evaluate a trained policy, or the nominal gait alone, on held-out seeded courses.

    quadimpact-evaluate RUN [--episodes 100] [--envs QuadImpact-v0 ...] [--out DIR]
                        [--blind-baseline results/blind_baseline]
    quadimpact-evaluate --pretrained [--episodes 20]
    quadimpact-evaluate --nominal [--episodes 30] [--difficulty 1.0] [--out results/nominal]

Per env (default: every terrain of the run's env family, at the run's difficulty), the
policy and the zero-action nominal gait (and, with ``--blind-baseline``, the best blind
constant of each terrain) run on the same courses, seeds
``TEST_SEED_BASE + i`` (never used in training or model selection): success rate (course
end reached), falls, distance, time to cross, mean and peak true impact force, and the
in-env estimator's contact agreement and F1 against PyBullet where it runs. Writes
``results.json``, ``results.md`` and (for a policy) ``frames.png``, a frame strip of one
episode on the first env, to ``--out`` (default ``RUN/evaluation``, ``results/pretrained``
or ``results/nominal``).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.config import best_blind_constants, load_run_config
from agents.policy import SavedPolicy, pretrained_dir
from agents.rollout import (
    SPAWN,
    TEST_SEED_BASE,
    EpisodeStats,
    constant_action,
    episode_rows,
    run_episode,
    summarise,
    zero_policy,
)
from estimator.fileio import save_figure, write_results
from quadenv import ENV_IDS, EVENT_ENV_IDS
from quadenv.rates import CONTROL_RATE_HZ

RENDER_EVERY = 10  # steps between candidate frames of the strip
COLUMNS = (("success_rate", "success", "{:.2f}"), ("fall_rate", "falls", "{:.2f}"),
           ("distance_m", "distance (m)", "{:.2f}"), ("time_to_cross_s", "time to cross (s)",
                                                       "{:.1f}"),
           ("mean_impact_n", "mean impact (N)", "{:.0f}"),
           ("peak_impact_n", "peak impact (N)", "{:.0f}"),
           ("contact_agreement", "contact agreement", "{:.3f}"),
           ("contact_f1", "contact F1", "{:.3f}"))


def run_episodes(env: gym.Env, policy, episodes: int, first_seed: int) -> list[EpisodeStats]:
    """``episodes`` episodes of ``policy`` on courses ``first_seed + i``."""
    return [run_episode(env, policy, first_seed + i) for i in range(episodes)]


def evaluate_nominal(env_id: str, episodes: int, first_seed: int = TEST_SEED_BASE,
                     **env_kwargs) -> list[EpisodeStats]:
    """The zero-action nominal gait on ``env_id`` (``env_kwargs`` passed to ``gym.make``)."""
    env = gym.make(env_id, **env_kwargs)
    stats = run_episodes(env, zero_policy(env.action_space), episodes, first_seed)
    env.close()
    return stats


def without_base(saved: SavedPolicy) -> dict:
    """``make_env`` overrides that take away what the policy acts on top of (its run's
    ``base_action`` and an event env's ``base_controller``), so the zero action is the
    nominal trot again."""
    bare = {"base_action": None}
    if "base_controller" in saved.config.env_kwargs:
        bare["base_controller"] = None
    return bare


def evaluate_policy(run_dir: Path, env_id: str, episodes: int, which: str = "best",
                    mask_impact: bool = False, nominal: bool = True,
                    first_seed: int = TEST_SEED_BASE, blind_constant: list[float] | None = None,
                    control_hz: float | None = None) -> dict[str, list[EpisodeStats]]:
    """Episodes of the saved policy (and of the nominal gait) on ``env_id``'s held-out
    courses; with ``blind_constant`` (clearance, step length, touchdown offset in [-1, 1])
    also that constant action on every leg, on the same courses, without a channel.
    ``control_hz``: run every env at that rate (its default policy step) instead of the
    run's own (a policy transferred to another rate)."""
    saved = SavedPolicy(run_dir, which, mask_impact=mask_impact)
    rate = {} if control_hz is None else {"control_hz": control_hz, "policy_hz": None}
    env = saved.make_env(env_id, **rate)
    policy = saved.bind(env)
    out = {"policy": run_episodes(env, policy, episodes, first_seed)}
    env.close()
    if nominal:  # the policy's env (same courses), its zero action the nominal trot
        env = saved.make_env(env_id, **without_base(saved), **rate)
        out["nominal"] = run_episodes(env, zero_policy(env.action_space), episodes, first_seed)
        env.close()
    if blind_constant is not None:
        # The clock trot with one constant swing action on every leg: v0 without its impact
        # channel, or the event env's blind arm (whose reflex entries do nothing).
        arm = "blind" if env_id in EVENT_ENV_IDS else "none"
        blind = saved.make_env(env_id, **without_base(saved), channel=arm, **rate)
        action = constant_action(tuple(blind_constant), blind.action_space.shape)
        out["best blind constant"] = run_episodes(blind, lambda obs: action, episodes,
                                                  first_seed)
        blind.close()
    return out


def frame_strip(run_dir: Path, env_id: str, path: Path, seed: int = TEST_SEED_BASE,
                frames: int = 8, which: str = "best") -> None:
    """A PNG of ``frames`` evenly spaced frames of one episode of the policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    saved = SavedPolicy(run_dir, which)
    env = saved.make_env(env_id, render_mode="rgb_array")
    policy = saved.bind(env)
    obs, _ = env.reset(seed=seed)
    images, times, done, step = [env.render()], [0.0], False, 0
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        step += 1
        done = terminated or truncated
        if step % RENDER_EVERY == 0 or done:  # rendering costs ~20 ms a frame
            images.append(env.render())
            times.append(step * env.unwrapped.dt)
    env.close()
    picks = np.linspace(0, len(images) - 1, min(frames, len(images))).round().astype(int)
    fig, axes = plt.subplots(1, len(picks), figsize=(2.2 * len(picks), 2.0))
    for ax, k in zip(np.atleast_1d(axes), picks, strict=True):
        ax.imshow(images[k])
        ax.set_title(f"t = {times[k]:.1f} s", fontsize=8)
        ax.axis("off")
    outcome = "reached the end" if info["is_success"] else f"fell ({info['fall']})" \
        if info["fall"] else "timed out"
    fig.suptitle(f"{env_id}, course seed {seed}: {outcome} at x = {info['x_position']:.2f} m",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def markdown(results: dict[str, dict[str, dict]]) -> str:
    head = "| env | policy | " + " | ".join(title for _, title, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for env_id, by_policy in results.items():
        for name, summary in by_policy.items():
            cells = [fmt.format(summary[key]) if summary[key] is not None else "-"
                     for key, _, fmt in COLUMNS]
            lines.append(f"| {env_id} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _nominal_only(env_id: str, episodes: int, difficulty: float, control_hz: float | None
                  ) -> dict[str, list]:
    rate = {} if control_hz is None else {"control_hz": control_hz}
    return {"nominal": evaluate_nominal(f"quadenv:{env_id}", episodes, difficulty=difficulty,
                                        **rate)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, nargs="?", help="run folder written by train_rl.py")
    parser.add_argument("--pretrained", action="store_true", help="the shipped policy")
    parser.add_argument("--nominal", action="store_true",
                        help="the zero-action nominal gait alone (no policy)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--envs", nargs="+", default=None,
                        choices=[*ENV_IDS, *EVENT_ENV_IDS],
                        help="default: every terrain of the policy's env family "
                             "(QuadImpact-v0's for --nominal)")
    parser.add_argument("--which", choices=("best", "final"), default="best")
    parser.add_argument("--difficulty", type=float, default=1.0,
                        help="terrain difficulty of --nominal (a policy uses its run's)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--blind-baseline", type=Path, default=None, metavar="REPORT",
                        help="quadimpact-blind-baseline's report (its folder or results.json): "
                             "the policy also runs against the best blind constant of each "
                             "terrain")
    parser.add_argument("--control-hz", type=float, default=None,
                        help="control (= physics) rate, Hz; default: a policy's own (a run "
                             "saved before issue 31: 1000), the env's default for --nominal")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if sum([args.pretrained, args.nominal, args.run is not None]) != 1:
        parser.error("give one of: a RUN folder, --pretrained or --nominal")
    if args.episodes < 1 or args.workers < 1 or not 0 <= args.difficulty <= 1:
        parser.error("need --episodes >= 1, --workers >= 1 and --difficulty in [0, 1]")
    if args.envs is None:
        family = ENV_IDS
        if args.run is not None or args.pretrained:
            saved, _ = load_run_config(pretrained_dir() if args.pretrained else args.run)
            family = EVENT_ENV_IDS if saved.is_event_env else ENV_IDS
        args.envs = list(family)
    n = len(args.envs)
    if args.nominal:
        out = args.out or Path("results/nominal")
        name = "nominal gait"
        with ProcessPoolExecutor(args.workers, mp_context=SPAWN) as pool:
            runs = list(pool.map(_nominal_only, args.envs, [args.episodes] * n,
                                 [args.difficulty] * n, [args.control_hz] * n))
    else:
        run_dir = pretrained_dir() if args.pretrained else args.run
        out = args.out or (Path("results/pretrained") if args.pretrained
                           else run_dir / "evaluation")
        # The shipped policy is named, not located: an install path says nothing to a reader.
        name = "pretrained" if args.pretrained else str(run_dir)
        SavedPolicy(run_dir, args.which)  # fail fast on a bad folder, before spawning workers
        constants = [None] * n
        if args.blind_baseline is not None:
            terrains = {**ENV_IDS, **EVENT_ENV_IDS}
            by_terrain = best_blind_constants(args.blind_baseline,
                                              tuple(terrains[e] for e in args.envs))
            constants = [by_terrain[terrains[e]] for e in args.envs]
        with ProcessPoolExecutor(args.workers, mp_context=SPAWN) as pool:
            runs = list(pool.map(evaluate_policy, [run_dir] * n, args.envs,
                                 [args.episodes] * n, [args.which] * n, [False] * n,
                                 [True] * n, [TEST_SEED_BASE] * n, constants,
                                 [args.control_hz] * n))
    results = {env_id: {arm: summarise(eps) for arm, eps in run.items()}
               for env_id, run in zip(args.envs, runs, strict=True)}
    out.mkdir(parents=True, exist_ok=True)
    payload = {"run": name, "episodes": args.episodes, "first_seed": TEST_SEED_BASE,
               "summary": results,
               "per_episode": {env_id: {arm: episode_rows(eps) for arm, eps in run.items()}
                               for env_id, run in zip(args.envs, runs, strict=True)}}
    if args.nominal:
        payload["difficulty"] = args.difficulty
    rate = args.control_hz or (CONTROL_RATE_HZ if args.nominal
                               else load_run_config(run_dir)[0].control_hz)
    payload["control_hz"] = rate
    table = markdown(results)
    write_results(out, payload, f"{args.episodes} held-out courses per env (seeds "
                  f"{TEST_SEED_BASE}+), control rate {rate:g} Hz\n\n{table}\n", indent=2)
    written = [out / "results.json", out / "results.md"]
    if not args.nominal:
        frame_strip(run_dir, args.envs[0], out / "frames.png", which=args.which)
        written.append(out / "frames.png")
    print(table)
    print("\nwrote " + ", ".join(str(p) for p in written))


if __name__ == "__main__":
    main()
