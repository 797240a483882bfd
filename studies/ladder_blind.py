"""The best blind gait per ladder level: a CMA-ES search over the 12 swing numbers (clearance,
step length, touchdown offset of each leg), with and without the IMU leveling reflex, on
validation courses (issue 33).

    quadimpact-ladder-blind [--kinds mixed] [--levels 6 8 10] [--reflex off on]
                            [--courses 12] [--generations 6] [--population 8]
                            [--finalists 4] [--recheck-courses 24] [--workers 2]
                            [--out results/ladder_blind]

For each (kind, level, reflex) CMA-ES (the ``cma`` package) starts from the mixed course's
shipped blind constant on every leg (``agents/data/best_blind.json``), step size
``--sigma``, and maximises the mean success over ``--courses`` validation courses
(``VALIDATION_SEED_BASE + i``; the ladder's unseen test courses are ``TEST_SEED_BASE + i``,
never searched on) plus a hundredth of the mean distance (m) to break ties; every candidate
is clipped to the action box. The blind arm has no contact channel, so the 16 reflex
entries of the action do nothing and stay 0. The report keeps each generation's best.

A search's best score is optimistic: with a dozen courses, the luckiest of ~50 candidates
wins (the first search, on 6 courses, picked candidates that then lost to the start point on
the test courses). So the pick is made in a second stage: the ``--finalists`` best distinct
candidates of the search and the start point are scored again on ``--recheck-courses``
fresh validation courses (``VALIDATION_SEED_BASE + RECHECK_OFFSET + i``), and the best
there is the pick, the start point included: the pick is only a change where the change held
up on courses it was not chosen on. ``quadimpact-ladder --blind-picks`` reads the picks.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from agents.rollout import VALIDATION_SEED_BASE, run_episode
from estimator.fileio import write_results
from quadenv.ladder import check_kind, check_level
from studies.common import run_local

ENV_ID = "QuadImpactEvents-v0"
DISTANCE_WEIGHT = 0.01  # per m: ties in success go to the candidate that walks further
RECHECK_OFFSET = 5_000  # the recheck's courses, inside the validation block, after the search's
_ENVS: dict = {}


def pick_key(kind: str, level: int, reflex: bool) -> str:
    return f"{kind}/{level}/{'reflex' if reflex else 'plain'}"


def evaluate(candidate: list[float], kind: str, level: int, reflex: bool,
             seeds: list[int]) -> dict:
    """Mean success and distance of the 12 swing numbers ``candidate`` as a constant action
    on the blind arm of the ladder ``kind`` at ``level`` over the courses ``seeds``."""
    import gymnasium as gym

    key = (kind, reflex)
    if key not in _ENVS:
        _ENVS[key] = gym.make(f"quadenv:{ENV_ID}", channel="blind", ladder=kind,
                              leveling=reflex)
    env = _ENVS[key]
    action = np.zeros(env.action_space.shape)
    action[:12] = np.clip(np.asarray(candidate, dtype=float), -1.0, 1.0)
    env.unwrapped.level = check_level(level)
    rows = [run_episode(env, lambda obs: action, seed) for seed in seeds]
    success = float(np.mean([r.success for r in rows]))
    distance = float(np.mean([r.distance for r in rows]))
    return {"success": success, "distance": distance,
            "score": success + DISTANCE_WEIGHT * distance}


def search(kind: str, level: int, reflex: bool, start: list[float], courses: int,
           generations: int, population: int, sigma: float, workers: int,
           seed: int = 0, finalists: int = 4, recheck_courses: int = 24) -> dict:
    """One CMA-ES search (``cma.CMAEvolutionStrategy``; a generation's candidates are
    evaluated in parallel), then the recheck: the ``finalists`` best distinct candidates
    and ``start`` on ``recheck_courses`` fresh validation courses; ``"best"`` is the best
    there (its ``"search_score"`` the score it was found with)."""
    import cma

    seeds = [VALIDATION_SEED_BASE + i for i in range(courses)]
    strategy = cma.CMAEvolutionStrategy(list(start), sigma, {
        "popsize": population, "bounds": [-1.0, 1.0], "seed": seed + 1, "verbose": -9})
    history, evaluated = [], []
    for generation in range(generations):
        candidates = [[round(float(v), 4) for v in c] for c in strategy.ask()]
        results = run_local([(evaluate, (c, kind, level, reflex, seeds)) for c in candidates],
                            workers)
        strategy.tell(candidates, [-r["score"] for r in results])
        evaluated += [{**r, "candidate": c} for r, c in zip(results, candidates, strict=True)]
        top = int(np.argmax([r["score"] for r in results]))
        history.append({"generation": generation, **evaluated[-len(results) + top]})
    ranked = sorted(evaluated, key=lambda e: -e["score"])
    finalist_rows = [{"candidate": [round(float(v), 4) for v in start], "search_score": None,
                      "search_success": None, "start": True}]
    for entry in ranked:
        if len(finalist_rows) > finalists:
            break
        if all(entry["candidate"] != f["candidate"] for f in finalist_rows):
            finalist_rows.append({"candidate": entry["candidate"],
                                  "search_score": entry["score"],
                                  "search_success": entry["success"], "start": False})
    recheck = [VALIDATION_SEED_BASE + RECHECK_OFFSET + i for i in range(recheck_courses)]
    scores = run_local([(evaluate, (f["candidate"], kind, level, reflex, recheck))
                        for f in finalist_rows], workers)
    finalist_rows = [{**f, **r} for f, r in zip(finalist_rows, scores, strict=True)]
    best = max(finalist_rows, key=lambda f: f["score"])
    return {"kind": kind, "level": level, "reflex": reflex, "courses": courses,
            "recheck_courses": recheck_courses,
            "evaluations": generations * population + len(finalist_rows),
            "best": best, "finalists": finalist_rows, "history": history}


def markdown(results: dict) -> str:
    lines = ["# The best blind gait per ladder level (CMA-ES)", "",
             f"`{results['command']}`: {results['courses']} validation courses per "
             f"candidate, {results['generations']} generations of {results['population']}, "
             f"then the {results['finalists']} best and the start point (the mixed course's "
             f"shipped constant) on {results['recheck_courses']} fresh validation courses, "
             f"where the pick is made; wall time {results['wall_seconds']:.0f} s. The "
             "search's best success is on the courses it was found on (optimistic); the "
             "recheck's are not; `quadimpact-ladder --blind-picks` scores the picks on the "
             "unseen test courses.", "",
             "| kind | level | reflex | search's best, its courses | start point, recheck | "
             "pick, recheck | pick's distance (m) | pick (FL, FR, HL, HR: clearance, step, "
             "touchdown) |", "|---|---|---|---|---|---|---|---|"]
    for entry in results["searches"]:
        best, finalists = entry["best"], entry["finalists"]
        start = next(f for f in finalists if f["start"])
        top = max((f["search_success"] for f in finalists if not f["start"]), default=None)
        top_text = "-" if top is None else f"{top:.2f}"
        pick = "the start point" if best["start"] else str(best["candidate"])
        lines.append(f"| {entry['kind']} | {entry['level']} | "
                     f"{'on' if entry['reflex'] else 'off'} | {top_text} | "
                     f"{start['success']:.2f} | {best['success']:.2f} | "
                     f"{best['distance']:.2f} | {pick} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    from agents.config import best_blind_action

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kinds", nargs="+", default=["mixed"])
    parser.add_argument("--levels", type=int, nargs="+", default=[6, 8, 10])
    parser.add_argument("--reflex", nargs="+", choices=("off", "on"), default=["off", "on"])
    parser.add_argument("--courses", type=int, default=12,
                        help="validation courses per candidate in the search")
    parser.add_argument("--finalists", type=int, default=4,
                        help="the search's best distinct candidates rechecked")
    parser.add_argument("--recheck-courses", type=int, default=24,
                        help="fresh validation courses of the recheck, where the pick is made")
    parser.add_argument("--generations", type=int, default=6)
    parser.add_argument("--population", type=int, default=8)
    parser.add_argument("--sigma", type=float, default=0.3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/ladder_blind"))
    args = parser.parse_args(argv)
    try:
        kinds = [check_kind(k) for k in args.kinds]
        levels = [check_level(k) for k in args.levels]
    except ValueError as error:
        parser.error(str(error))
    if min(args.courses, args.generations, args.population - 1, args.workers,
           args.recheck_courses) < 1 or args.finalists < 0 or not args.sigma > 0:
        parser.error("need --courses, --generations, --workers, --recheck-courses >= 1, "
                     "--finalists >= 0, --population >= 2 and --sigma > 0")
    if args.courses + args.recheck_courses > RECHECK_OFFSET:
        parser.error(f"--courses must stay below the recheck's courses ({RECHECK_OFFSET})")
    start_point = list(np.tile(best_blind_action("mixed"), 4))
    started = time.perf_counter()
    searches = []
    for kind in kinds:
        for level in levels:
            for reflex in (r == "on" for r in args.reflex):
                entry = search(kind, level, reflex, start_point, args.courses,
                               args.generations, args.population, args.sigma, args.workers,
                               finalists=args.finalists,
                               recheck_courses=args.recheck_courses)
                searches.append(entry)
                print(f"{pick_key(kind, level, reflex)}: recheck success "
                      f"{entry['best']['success']:.2f}"
                      + (" (the start point)" if entry["best"]["start"] else ""), flush=True)
    command = ("quadimpact-ladder-blind --kinds " + " ".join(kinds) + " --levels "
               + " ".join(map(str, levels)) + " --reflex " + " ".join(args.reflex)
               + f" --courses {args.courses} --generations {args.generations} "
               f"--population {args.population} --sigma {args.sigma:g} --finalists "
               f"{args.finalists} --recheck-courses {args.recheck_courses}")
    results = {"command": command, "courses": args.courses, "generations": args.generations,
               "finalists": args.finalists, "recheck_courses": args.recheck_courses,
               "population": args.population, "sigma": args.sigma,
               "wall_seconds": time.perf_counter() - started, "searches": searches,
               "picks": {pick_key(e["kind"], e["level"], e["reflex"]): e["best"]["candidate"]
                         for e in searches}}
    text = markdown(results)
    write_results(args.out, results, text, indent=1)
    print(text)


if __name__ == "__main__":
    main()
