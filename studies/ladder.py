"""Every controller on the terrain ladder (issue 33): success against level, one line per
controller, on the same unseen courses.

    quadimpact-ladder [--kinds mixed bars steps stairs] [--levels 0 1 ... 14] [--courses 10]
                      [--controllers nominal blind blind+reflex scripted-estimated ...]
                      [--policy RUN ...] [--workers 2] [--out results/ladder]

Controllers (``CONTROLLERS``), all on ``QuadImpactEvents-v0``'s gait at the env's defaults
(500 Hz, the default estimator):

* ``nominal``: the blind arm's zero action, the nominal trot;
* ``blind``, ``blind+reflex``: the best blind constant as a constant action in the blind
  arm, without and with the IMU leveling reflex: each level's CMA-ES pick of the 12 swing
  numbers (``quadimpact-ladder-blind``, ``--blind-picks``) where it was searched, else the
  mixed course's pick shipped in ``agents/data/best_blind.json``;
* ``scripted-estimated``, ``scripted-true`` (and ``+reflex``): the scripted event gait of
  ``studies.scripted`` on top of that constant (the env's ``base_action``: the level's pick
  of the same reflex setting where there is one), fed the estimated or PyBullet's true
  contact channel;
* ``--policy RUN``: a saved policy (its own env settings), deterministic, named after the
  run folder.

Courses: at every (kind, level) the seeds ``TEST_SEED_BASE + i``, i < ``--courses`` (the
held-out test courses), the same for every controller. Per (controller, kind, level):
success, falls, distance, cost of transport and peak impact with 95 % bootstrap intervals
over the courses; per (controller, kind) the terrain level reached
(``studies.stats.level_reached``: the highest level with success >= 0.5) with its interval.
Writes ``results.json`` and ``results.md`` to ``--out``, and ``success_<kind>.png``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from agents.rollout import TEST_SEED_BASE, run_episode
from estimator.fileio import write_results
from quadenv.ladder import LADDER, LADDER_KINDS, check_kind, check_level, ladder_table
from studies.common import run_local
from studies.stats import bootstrap_interval, level_reached

CONTROLLERS = ("nominal", "blind", "blind+reflex", "scripted-estimated",
               "scripted-estimated+reflex", "scripted-true", "scripted-true+reflex")
METRICS = ("success", "fall", "distance", "cost_of_transport", "peak_impact")
ENV_ID = "QuadImpactEvents-v0"
DEFAULT_COURSE_LENGTH = 6.0  # m: the env's default finish line
_ENVS: dict = {}  # per worker process: envs by (controller, kind)
_PICKS: dict = {}  # per worker process: the blind picks by file


def controller_env(name: str, kind: str, base: list[float] | None = None,
                   course_length: float = DEFAULT_COURSE_LENGTH):
    """(env, policy) of controller ``name`` on the ladder of ``kind`` (cached per worker);
    ``base``: the 12 swing numbers a blind or scripted controller acts on instead of the
    mixed course's shipped constant; ``course_length``: the finish line's x of every
    controller but a saved policy (which keeps its own)."""
    import gymnasium as gym

    from agents.config import best_blind_action
    from quadenv.event_env import N_ACTIONS

    key = (name, kind, None if base is None else tuple(base), float(course_length))
    if key in _ENVS:
        return _ENVS[key]
    if name.startswith("policy:"):
        from agents.policy import SavedPolicy

        saved = SavedPolicy(Path(name[len("policy:"):]))
        env = saved.make_env(ladder=kind)
        _ENVS[key] = env, saved.bind(env)
        return _ENVS[key]
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {CONTROLLERS} or "
                         "policy:RUN")
    reflex = name.endswith("+reflex")
    swing = np.zeros(N_ACTIONS)  # the 12 swing numbers, the reflex entries 0
    swing[:12] = list(best_blind_action("mixed")) * 4 if base is None else list(base)
    length = {"course_length": float(course_length)}
    if name == "nominal":
        env = gym.make(f"quadenv:{ENV_ID}", channel="blind", ladder=kind, **length)
        policy = (lambda zero: (lambda obs: zero))(np.zeros(env.action_space.shape))
    elif name.startswith("blind"):
        env = gym.make(f"quadenv:{ENV_ID}", channel="blind", ladder=kind, leveling=reflex,
                       **length)
        policy = (lambda a: (lambda obs: a))(swing)
    else:
        channel = name.split("-")[1].split("+")[0]
        # The env runs the scripted rules under a zero action (a new controller each
        # episode), as under a residual policy.
        env = gym.make(f"quadenv:{ENV_ID}", channel=channel, ladder=kind, leveling=reflex,
                       base_action=tuple(swing), base_controller="scripted", **length)
        policy = (lambda zero: (lambda obs: zero))(np.zeros(env.action_space.shape))
    _ENVS[key] = env, policy
    return _ENVS[key]


def blind_pick(picks_path: str | None, kind: str, level: int, reflex: bool
               ) -> list[float] | None:
    """The 12 swing numbers ``quadimpact-ladder-blind`` picked for (kind, level, reflex), or
    None (no file given, or no search of that level)."""
    if picks_path is None:
        return None
    from estimator.fileio import read_results
    from studies.ladder_blind import pick_key

    if picks_path not in _PICKS:
        _PICKS[picks_path] = read_results(Path(picks_path))["picks"]
    return _PICKS[picks_path].get(pick_key(kind, level, reflex))


def run_course(name: str, kind: str, level: int, seed: int,
               picks_path: str | None = None,
               course_length: float = DEFAULT_COURSE_LENGTH) -> dict:
    """One course of ``kind`` at ``level`` (seed ``seed``) under controller ``name``; the
    blind controllers act, and the scripted ones act on, the level's searched pick where
    ``picks_path`` has one. ``course_length``: as ``controller_env``'s (the arms study's
    runs may walk shorter courses)."""
    pick = None if name == "nominal" or name.startswith("policy:") else \
        blind_pick(picks_path, kind, level, name.endswith("+reflex"))
    env, policy = controller_env(name, kind, pick, course_length)
    env.unwrapped.level = check_level(level)  # the next reset's level
    stats = run_episode(env, policy, seed)
    return {"controller": name, "kind": kind, "level": level, "seed": seed,
            "searched_pick": pick is not None,
            "success": float(stats.success), "fall": float(stats.fall is not None),
            "fall_reason": stats.fall, "distance": stats.distance,
            "cost_of_transport": stats.cost_of_transport, "peak_impact": stats.peak_impact}


def summarise(rows: list[dict]) -> dict:
    """Per controller and kind: each level's metrics with intervals, and the level reached."""
    out: dict = {}
    for name in dict.fromkeys(r["controller"] for r in rows):
        out[name] = {}
        for kind in dict.fromkeys(r["kind"] for r in rows):
            mine = [r for r in rows if r["controller"] == name and r["kind"] == kind]
            levels = sorted({r["level"] for r in mine})
            per_level, success = {}, {}
            for level in levels:
                runs = sorted((r for r in mine if r["level"] == level), key=lambda r: r["seed"])
                success[level] = [r["success"] for r in runs]
                per_level[str(level)] = {"courses": len(runs), **{
                    metric: _interval([r[metric] for r in runs]) for metric in METRICS}}
            reached = level_reached(success)
            out[name][kind] = {"levels": per_level, "level_reached": list(reached)}
    return out


def _interval(values: list) -> list[float] | None:
    values = [v for v in values if v is not None]
    return list(bootstrap_interval(np.asarray(values, dtype=float))) if values else None


def markdown(results: dict) -> str:
    def cell(v, fmt="{:.2f}"):
        return "-" if v is None else f"{fmt.format(v[0])} [{fmt.format(v[1])}, {fmt.format(v[2])}]"

    lines = ["# Every controller on the terrain ladder", "",
             f"`{results['command']}`: {results['courses']} unseen courses per level (seeds "
             f"{TEST_SEED_BASE}..{TEST_SEED_BASE + results['courses'] - 1}), the same for "
             f"every controller; wall time {results['wall_seconds']:.0f} s. Mean [95 % "
             "bootstrap interval over courses]. Level reached: the highest level with "
             "success ≥ 0.5, [its 95 % bootstrap interval]. "
             + ("The blind controllers act, and the scripted ones act on, each level's CMA-ES "
                "pick "
                f"(`{results['blind_picks']}`) where it was searched, else the mixed course's "
                "shipped constant." if results.get("blind_picks") else
                "The blind controllers act, and the scripted ones act on, the mixed course's "
                "shipped constant at every level (no per-level search given: "
                "`--blind-picks`)."),
             "", "## The ladder", "", ladder_table(), "", "## Terrain level reached", "",
             "| controller | " + " | ".join(results["kinds"]) + " |",
             "|---|" + "---|" * len(results["kinds"])]
    for name, kinds in results["summary"].items():
        lines.append(f"| {name} | " + " | ".join(
            "{} [{}, {}]".format(*kinds[k]["level_reached"]) for k in results["kinds"]) + " |")
    for kind in results["kinds"]:
        lines += ["", f"## {kind}: success per level", "",
                  "| controller | " + " | ".join(str(k) for k in results["levels"]) + " |",
                  "|---|" + "---|" * len(results["levels"])]
        for name, kinds in results["summary"].items():
            lines.append(f"| {name} | " + " | ".join(
                f"{kinds[kind]['levels'][str(k)]['success'][0]:.2f}"
                for k in results["levels"]) + " |")
        lines += ["", f"Falls, distance, cost of transport, peak impact ({kind}):", "",
                  "| controller | level | success | falls | distance (m) | cost of transport "
                  "| peak impact (N) |", "|---|---|---|---|---|---|---|"]
        for name, kinds in results["summary"].items():
            for k in results["levels"]:
                m = kinds[kind]["levels"][str(k)]
                lines.append(f"| {name} | {k} | {cell(m['success'])} | {cell(m['fall'])} | "
                             f"{cell(m['distance'])} | {cell(m['cost_of_transport'])} | "
                             f"{cell(m['peak_impact'], '{:.0f}')} |")
    return "\n".join(lines) + "\n"


def plot(results: dict, out: Path) -> None:
    """``success_<kind>.png``: success against level, one line per controller, intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from estimator.fileio import save_figure

    for kind in results["kinds"]:
        fig, ax = plt.subplots(figsize=(6.0, 3.3), dpi=72)
        for name, kinds in results["summary"].items():
            levels = results["levels"]
            s = np.array([kinds[kind]["levels"][str(k)]["success"] for k in levels])
            ax.plot(levels, s[:, 0], marker="o", ms=3, label=name)
            ax.fill_between(levels, s[:, 1], s[:, 2], alpha=0.15)
        ax.axhline(0.5, color="grey", lw=0.6, ls=":")
        ax.set(xlabel="terrain level", ylabel="success", ylim=(-0.02, 1.02),
               title=f"{kind}: success against level (95 % bootstrap)")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        save_figure(fig, out / f"success_{kind}.png")
        plt.close(fig)


def rounded_rows(rows: list[dict], digits: int = 4) -> list[dict]:
    """The episodes' rows with every float to ``digits`` significant digits (success and
    falls are 0 or 1, and a distance, cost of transport or peak force has no more real
    precision), for the report's JSON."""
    return [{k: float(f"{v:.{digits}g}") if isinstance(v, float) else v
             for k, v in row.items()} for row in rows]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kinds", nargs="+", default=list(LADDER_KINDS))
    parser.add_argument("--levels", type=int, nargs="+", default=[r.level for r in LADDER])
    parser.add_argument("--courses", type=int, default=10, help="courses per level")
    parser.add_argument("--controllers", nargs="*", default=list(CONTROLLERS))
    parser.add_argument("--policy", type=Path, nargs="*", default=[],
                        help="saved policies (run folders) to put on the ladder too")
    parser.add_argument("--blind-picks", type=Path, default=None,
                        help="quadimpact-ladder-blind's results: the blind controllers act "
                             "each level's searched pick (else the mixed course's constant)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/ladder"))
    args = parser.parse_args(argv)
    try:
        kinds = [check_kind(k) for k in args.kinds]
        levels = sorted({check_level(k) for k in args.levels})
    except ValueError as error:
        parser.error(str(error))
    unknown = sorted(set(args.controllers) - set(CONTROLLERS))
    if unknown:
        parser.error(f"unknown controllers {unknown}; choose from {CONTROLLERS}")
    if args.courses < 2:
        parser.error("--courses must be >= 2 (an interval needs two courses)")
    names = [*args.controllers, *(f"policy:{run}" for run in args.policy)]
    picks = None if args.blind_picks is None else str(args.blind_picks)
    tasks = [(run_course, (name, kind, level, TEST_SEED_BASE + i, picks)) for name in names
             for kind in kinds for level in levels for i in range(args.courses)]
    start = time.perf_counter()
    print(f"{len(tasks)} episodes on {args.workers} workers", flush=True)
    rows = run_local(tasks, args.workers)
    command = ("quadimpact-ladder --kinds " + " ".join(kinds) + " --levels "
               + " ".join(str(k) for k in levels) + f" --courses {args.courses} --controllers "
               + " ".join(args.controllers)
               + ("" if not args.policy else " --policy " + " ".join(map(str, args.policy)))
               + ("" if picks is None else f" --blind-picks {picks}"))
    results = {"command": command, "kinds": kinds, "levels": levels, "courses": args.courses,
               "blind_picks": picks,
               "picks_used": None if picks is None else {
                   f"{k}/{lv}/{'reflex' if r else 'plain'}": blind_pick(picks, k, lv, r)
                   for k in kinds for lv in levels for r in (False, True)
                   if blind_pick(picks, k, lv, r) is not None},
               "wall_seconds": time.perf_counter() - start,
               "summary": summarise(rows), "runs": rounded_rows(rows)}
    text = markdown(results)
    write_results(args.out, results, text, indent=1)
    plot(results, args.out)
    print(text)


if __name__ == "__main__":
    main()
