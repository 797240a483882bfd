"""Train a terrain-adaptive policy on a QuadImpact env with Stable-Baselines3 (the main job).

``quadimpact-train`` and ``python train_rl.py`` both run ``main``.

    python train_rl.py                       # PPO, the event env's mixed ladder, estimated arm,
                                             # a residual on the scripted event rules
    python train_rl.py --ladder none --no-leveling   # issue 31's main job: today's mixed course
    python train_rl.py --channel true --base-action nominal
    python train_rl.py --base-controller none   # the policy alone on the gait (issue 33's first)
    python train_rl.py --history 8              # 8 steps (192 ms) of contact features
    python train_rl.py --env QuadImpact-v0 --algo sac --channel none --out runs/sac-none
    python train_rl.py --resume runs/ppo-estimated-s0 [--timesteps 600000]

Only parses arguments; the work is in ``agents.training.train``. Writes the run folder
described there (config with package versions, TensorBoard logs, checkpoints, the best
policy on held-out courses, VecNormalize statistics next to every saved model).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

MAIN_JOB_ENV = "QuadImpactEvents-v0"


class _DeprecatedImpactObs(argparse.Action):
    """``--impact-obs``: the old name of ``--channel`` on QuadImpact-v0 (one release)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"quadimpact-train: warning: {option_string} is deprecated; use --channel "
              f"{values}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from agents.config import (
        ALGOS,
        CHANNELS,
        DEFAULT_EVAL_LEVELS,
        DEFAULT_START_LEVEL,
        IMPACT_OBS,
        TrainConfig,
        best_blind_action,
    )
    from quadenv import ENV_IDS, EVENT_ENV_IDS
    from quadenv.ladder import LADDER_KINDS, TOP_LEVEL

    defaults = TrainConfig()
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--algo", choices=ALGOS, default=defaults.algo, help="SB3 algorithm")
    parser.add_argument("--env", default=MAIN_JOB_ENV,
                        choices=[*ENV_IDS, *EVENT_ENV_IDS],
                        help="registered ID: QuadImpact-v0's family (clock trot, impact "
                             "channel) or QuadImpactEvents-v0's (contact events, arms)")
    parser.add_argument("--channel", choices=list(dict.fromkeys([*CHANNELS, *IMPACT_OBS])),
                        default=defaults.channel,
                        help=f"what the policy observes. QuadImpactEvents-v0's arm {CHANNELS}: "
                             "the contact channel its events and features read (blind and "
                             f"currents: none); QuadImpact-v0's impact channel {IMPACT_OBS}: "
                             "from motor currents, PyBullet's contact, or none")
    parser.add_argument("--impact-obs", dest="channel", choices=IMPACT_OBS,
                        action=_DeprecatedImpactObs, default=argparse.SUPPRESS,
                        help="deprecated alias of --channel (QuadImpact-v0's values)")
    parser.add_argument("--difficulty", type=float, default=defaults.difficulty,
                        help="terrain difficulty in [0, 1] (with --curriculum, the target)")
    parser.add_argument("--curriculum", action=argparse.BooleanOptionalAction, default=None,
                        help=f"v0: ramp the difficulty up from {defaults.curriculum_start} to "
                             "--difficulty over the first "
                             f"{defaults.curriculum_fraction * 100:.0f}%% of the steps; event "
                             "env: its adaptive curriculum from "
                             f"{defaults.curriculum_start} (instead of --difficulty "
                             "throughout). None: on for an event env, off for v0")
    parser.add_argument("--base-action", choices=("best-blind", "nominal"), default=None,
                        help="what the zero action means: the best blind constant of the "
                             f"mixed course {best_blind_action('mixed')} (the policy learns a "
                             "residual on it) or the nominal trot. None: best-blind for an event "
                             "env, nominal for v0")
    parser.add_argument("--base-controller", choices=("none", "scripted"), default=None,
                        help="event env: a controller under the policy, which learns a "
                             "residual on it; scripted: the scripted event rules "
                             "(quadenv.scripted: heading hold, high swings after a "
                             "collision), on top of --base-action. None: scripted for an "
                             "event env, none for v0")
    parser.add_argument("--history", type=int, default=None,
                        help="event env: the env steps of contact features in the "
                             "observation (a frame history of the contact channel, 24 ms a "
                             "step). None: the env's default (quadenv.observation."
                             "DEFAULT_HISTORY)")
    parser.add_argument("--leveling", action=argparse.BooleanOptionalAction, default=None,
                        help="event env: the IMU leveling reflex under the gait "
                             "(quadenv.leveling). None: on for an event env (a resumed run "
                             "keeps its own)")
    parser.add_argument("--ladder", choices=[*LADDER_KINDS, "none"], default=None,
                        help="event env: train on the terrain ladder of this kind "
                             "(quadenv.ladder), the level moved by the curriculum; none: the "
                             "env ID's course at --difficulty. None: mixed for an event env")
    parser.add_argument("--start-level", type=int, default=DEFAULT_START_LEVEL,
                        help=f"ladder: every training env's first level (0..{TOP_LEVEL})")
    parser.add_argument("--eval-levels", type=int, nargs="+", default=list(DEFAULT_EVAL_LEVELS),
                        help="ladder: the validation courses cycle through these levels "
                             "(model selection: their mean success)")
    parser.add_argument("--estimator", default=None,
                        help="the contact estimator behind the estimated channel, by its "
                             "registered name (estimator.registry: momentum-hybrid, "
                             "momentum-observer, ann-ukf, ...; third-party ones through the "
                             "entry-point group quadimpact.estimators). None: the default at "
                             "the rate, momentum-hybrid (a resumed run keeps its own)")
    parser.add_argument("--timesteps", type=int, default=None,
                        help=f"total env steps, all envs together; None: {defaults.timesteps}, "
                             "or the resumed run's own")
    parser.add_argument("--control-hz", type=float, default=defaults.control_hz,
                        help="control (= physics) rate, Hz; 1000: the rate before issue 31")
    parser.add_argument("--n-envs", type=int, default=defaults.n_envs,
                        help="envs per run (SubprocVecEnv when > 1, unless --vec-env dummy)")
    parser.add_argument("--vec-env", choices=("subproc", "dummy"), default=defaults.vec_env,
                        help="subproc: one process per env; dummy: all in this process")
    parser.add_argument("--seed", type=int, default=defaults.seed,
                        help="seeds the envs (env i: seed + i), the policy and torch")
    parser.add_argument("--eval-freq", type=int, default=defaults.eval_freq,
                        help="env steps between evaluations on held-out courses")
    parser.add_argument("--eval-episodes", type=int, default=defaults.eval_episodes,
                        help="held-out courses per evaluation")
    parser.add_argument("--eval-workers", type=int, choices=(0, 1), default=defaults.eval_workers,
                        help="1: evaluate in an own process while training goes on; 0: inline")
    parser.add_argument("--out", type=Path, default=None,
                        help="run folder; None: runs/<algo>-[events-]<channel>-s<seed>")
    parser.add_argument("--resume", type=Path, default=None, metavar="RUN",
                        help="continue RUN from its newest checkpoint with its saved options "
                             "(--timesteps may raise the total)")
    parser.add_argument("--no-progress-bar", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def config_from_args(args: argparse.Namespace):
    """(TrainConfig, run folder) from the parsed options; exits with a message on a bad
    combination."""
    from agents.config import TrainConfig, best_blind_action, load_run_config
    from quadenv import EVENT_ENV_IDS

    if args.resume is not None:
        config, _ = load_run_config(args.resume)
        if args.timesteps is not None:
            config = dataclasses.replace(config, timesteps=args.timesteps)
        run_dir = args.resume
    else:
        event_env = args.env in EVENT_ENV_IDS
        curriculum = event_env if args.curriculum is None else args.curriculum
        base = args.base_action or ("best-blind" if event_env else "nominal")
        env_kwargs = ({"base_action": list(best_blind_action("mixed"))} if base == "best-blind"
                      else {})
        if args.leveling and not event_env:
            sys.exit(f"quadimpact-train: error: --leveling needs an event env "
                     f"(QuadImpactEvents-v0's family), not {args.env}")
        under = args.base_controller or ("scripted" if event_env else "none")
        if under != "none":
            if not event_env:
                sys.exit(f"quadimpact-train: error: --base-controller needs an event env "
                         f"(QuadImpactEvents-v0's family), not {args.env}")
            env_kwargs["base_controller"] = under
        if args.ladder not in (None, "none") and not event_env:
            sys.exit(f"quadimpact-train: error: --ladder needs an event env "
                     f"(QuadImpactEvents-v0's family), not {args.env}")
        if event_env if args.leveling is None else args.leveling:
            env_kwargs["leveling"] = True
        if args.history is not None:
            if not event_env:
                sys.exit(f"quadimpact-train: error: --history needs an event env "
                         f"(QuadImpactEvents-v0's family), not {args.env}")
            if args.history < 1:
                sys.exit(f"quadimpact-train: error: --history must be a whole number of "
                         f"env steps >= 1, got {args.history}")
            env_kwargs["history"] = args.history
        ladder = (("mixed" if event_env else None) if args.ladder is None
                  else None if args.ladder == "none" else args.ladder)
        try:
            config = TrainConfig(
                algo=args.algo, env_id=args.env, channel=args.channel,
                difficulty=args.difficulty, curriculum=curriculum, env_kwargs=env_kwargs,
                n_envs=args.n_envs, vec_env=args.vec_env, seed=args.seed,
                control_hz=args.control_hz, ladder=ladder, start_level=args.start_level,
                eval_levels=tuple(args.eval_levels) if ladder is not None else (),
                **({} if args.estimator is None else {"estimator": args.estimator}),
                eval_freq=args.eval_freq,
                eval_episodes=args.eval_episodes, eval_workers=args.eval_workers,
                timesteps=args.timesteps if args.timesteps is not None
                else TrainConfig().timesteps)
        except ValueError as err:
            sys.exit(f"quadimpact-train: error: {err}")
        family = "events-" if event_env else ""
        run_dir = args.out or Path("runs") / f"{args.algo}-{family}{config.arm}-s{args.seed}"
    return config, run_dir


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    from agents.training import train

    config, run_dir = config_from_args(args)
    print(f"training {config.algo.upper()} on {config.env_id} ({config.arm} arm) for "
          f"{config.timesteps} steps -> {run_dir}")
    summary = train(config, run_dir, resume=args.resume is not None,
                    progress_bar=not args.no_progress_bar, argv=sys.argv[1:] if argv is None
                    else argv)
    best = summary["best_eval"]
    rate = summary["collect_steps_per_s"]
    print(f"done in {summary['wall_seconds'] / 60:.1f} min"
          + (f", {rate:.0f} env steps/s while collecting" if rate else ""))
    if best is not None:
        print(f"best on {config.eval_episodes} held-out courses: success "
              f"{best['success_rate']:.2f}, distance {best['distance_m']:.2f} m "
              f"(at {best['timesteps']} steps) -> {run_dir / 'best'}")


if __name__ == "__main__":
    main()
