"""The best blind gait: one constant action, searched per terrain on validation courses.

    quadimpact-blind-baseline [--clearance -1 -0.5 0 0.5 1] [--step-length 0 0.5]
                              [--touchdown -1 -0.5 0 0.5 1] [--episodes 6]
                              [--test-episodes 100] [--terrains flat steps obstacles mixed]
                              [--workers 2] [--leveling] [--out results/blind_baseline]
                              (with --leveling: --out results/blind_baseline_leveling)
                              [--ship]
    quadimpact-blind-baseline --ship-from results/blind_baseline

The baseline a learned policy must beat (issue 14). The blind arm of ``QuadImpactEvents-v0``
(channel "blind": no events, the clock's trot) walks with one constant action: the three
swing parameters (clearance, step length, touchdown offset, each in [-1, 1] as the action
maps them, ``trot.TrotParams``), the same for the four legs, on the grid of the given
levels; the reflex dimensions do nothing without events and stay 0. Every candidate runs
the same ``--episodes`` validation courses per terrain (seeds ``VALIDATION_SEED_BASE + i``)
and is ranked by success rate, then mean distance. The best per terrain then runs the
test courses (``TEST_SEED_BASE + i``, the study's) beside the zero action (the nominal
gait) and issue 14's reference constant (clearance +0.5, touchdown +0.3): success, falls and
distance with 95 % bootstrap intervals over courses. Writes ``results.json`` and
``results.md`` to ``--out``.

``--ship`` then writes the best constant per terrain to the package's
``agents/data/best_blind.json`` (``agents.config.best_blind_action`` reads it: on mixed,
what the main job's zero action means), naming the results file and the validation courses
it was chosen on; ``--ship-from REPORT`` does that for an earlier search, searching
nothing.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.config import best_blind_constants, best_blind_path
from agents.rollout import constant_action
from estimator.fileio import atomic_path, read_results, results_json_path, write_results
from studies.common import SPAWN, TERRAIN_ENVS, TERRAINS, TEST_SEED_BASE, VALIDATION_SEED_BASE
from studies.stats import bootstrap_interval

DEFAULT_LEVELS = {"clearance": (-1.0, -0.5, 0.0, 0.5, 1.0), "step_length": (0.0, 0.5),
                  "touchdown": (-1.0, -0.5, 0.0, 0.5, 1.0)}
REFERENCE = (0.5, 0.0, 0.3)  # issue 14: clearance +0.5, touchdown +0.3
NOMINAL = (0.0, 0.0, 0.0)
_ENVS: dict[str, object] = {}  # in a worker: one blind env per terrain


def run_course(terrain: str, candidate: tuple[float, float, float], seed: int,
               course_length: float = 6.0, leveling: bool = False) -> dict:
    """One blind episode with the constant action (``leveling``: the env's IMU leveling
    reflex on, ``quadenv.leveling``); its outcome as a plain dict."""
    key = f"{terrain}/{course_length}/{leveling}"
    if key not in _ENVS:
        _ENVS[key] = gym.make(f"quadenv:{TERRAIN_ENVS[terrain]}", channel="blind",
                              course_length=course_length, leveling=leveling)
    env = _ENVS[key]
    action = constant_action(candidate)
    _, info = env.reset(seed=seed)
    start = info["x_position"]
    while True:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return {"terrain": terrain, "candidate": list(candidate), "seed": seed,
            "success": float(info["is_success"]), "fall": float(bool(info["fall"])),
            "fall_reason": info["fall"] or None, "distance": float(info["x_position"] - start)}


def rank(rows: list[dict]) -> list[dict]:
    """Candidates of one terrain, best first: mean success, then mean distance."""
    by_candidate: dict[tuple, list[dict]] = {}
    for row in rows:
        by_candidate.setdefault(tuple(row["candidate"]), []).append(row)
    scored = [{"candidate": list(c), "episodes": len(r),
               "success": float(np.mean([x["success"] for x in r])),
               "falls": float(np.mean([x["fall"] for x in r])),
               "distance": float(np.mean([x["distance"] for x in r]))}
              for c, r in by_candidate.items()]
    return sorted(scored, key=lambda s: (-s["success"], -s["distance"], s["candidate"]))


def grid(levels: dict[str, tuple[float, ...]]) -> list[tuple[float, float, float]]:
    return [tuple(float(v) for v in c) for c in itertools.product(
        levels["clearance"], levels["step_length"], levels["touchdown"])]


def summarise_test(rows: list[dict]) -> dict:
    out = {}
    for metric, key in (("success", "success"), ("falls", "fall"), ("distance", "distance")):
        mean, low, high = bootstrap_interval(np.array([r[key] for r in rows]))
        out[metric] = {"mean": mean, "low": low, "high": high}
    out["episodes"] = len(rows)
    return out


def search(terrains: tuple[str, ...], levels: dict, episodes: int, test_episodes: int,
           workers: int, course_length: float = 6.0, leveling: bool = False) -> dict:
    """The search and the test runs (see the module docstring) as a plain dict;
    ``leveling``: every course walked with the env's IMU leveling reflex on."""
    candidates = grid(levels)
    start = time.perf_counter()
    tasks = [(t, c, VALIDATION_SEED_BASE + i, course_length, leveling) for t in terrains
             for c in candidates for i in range(episodes)]
    with ProcessPoolExecutor(workers, mp_context=SPAWN) as pool:
        rows = list(pool.map(run_course, *zip(*tasks, strict=True), chunksize=4))
        ranked = {t: rank([r for r in rows if r["terrain"] == t]) for t in terrains}
        validation_seconds = time.perf_counter() - start
        test_policies = {t: {"best blind constant": tuple(ranked[t][0]["candidate"]),
                             "nominal (zero action)": NOMINAL, "issue 14 reference": REFERENCE}
                         for t in terrains}
        tests = [(t, name, c, TEST_SEED_BASE + i) for t in terrains
                 for name, c in test_policies[t].items() for i in range(test_episodes)]
        test_rows = list(pool.map(run_course, [x[0] for x in tests], [x[2] for x in tests],
                                  [x[3] for x in tests], [course_length] * len(tests),
                                  [leveling] * len(tests), chunksize=4))
    test = {t: {name: {"candidate": list(c), **summarise_test(
        [r for r, x in zip(test_rows, tests, strict=True) if x[0] == t and x[1] == name])}
        for name, c in test_policies[t].items()} for t in terrains}
    return {"levels": {k: list(v) for k, v in levels.items()}, "episodes": episodes,
            "test_episodes": test_episodes, "workers": workers, "leveling": leveling,
            "validation_seconds": validation_seconds,
            "wall_seconds": time.perf_counter() - start,
            "validation_top": {t: ranked[t][:5] for t in terrains}, "test": test,
            "validation_runs": rows}


def markdown(results: dict, command: str) -> str:
    lines = ["# The best blind gait: a constant action per terrain", "",
             f"`{command}`: {len(grid({k: tuple(v) for k, v in results['levels'].items()}))} "
             f"constant actions x {results['episodes']} validation courses per terrain "
             f"(seeds {VALIDATION_SEED_BASE}+), the best then on {results['test_episodes']} "
             f"test courses (seeds {TEST_SEED_BASE}+); action = (clearance, step length, "
             "touchdown offset) on every leg, in [-1, 1]"
             + ("; every course with the IMU leveling reflex on (`quadenv.leveling`)"
                if results.get("leveling") else "") + ". Wall time "
             f"{results['wall_seconds']:.0f} s on {results['workers']} "
             f"worker{'s' * (results['workers'] != 1)}.", "",
             "| terrain | policy | action | success [95 %] | falls [95 %] | distance (m) |",
             "|---|---|---|---|---|---|"]

    def cell(m: dict, fmt: str = "{:.2f}") -> str:
        return f"{fmt.format(m['mean'])} [{fmt.format(m['low'])}, {fmt.format(m['high'])}]"

    for terrain, policies in results["test"].items():
        for name, row in policies.items():
            action = "(" + ", ".join(f"{v:+.1f}" for v in row["candidate"]) + ")"
            lines.append(f"| {terrain} | {name} | {action} | {cell(row['success'])} | "
                         f"{cell(row['falls'])} | {cell(row['distance'])} |")
    lines += ["", "Validation, the five best per terrain (success, falls, distance):", ""]
    for terrain, top in results["validation_top"].items():
        best = "; ".join("(" + ", ".join(f"{v:+.1f}" for v in s["candidate"]) +
                         f") {s['success']:.2f} / {s['falls']:.2f} / {s['distance']:.2f} m"
                         for s in top)
        lines.append(f"- {terrain}: {best}")
    return "\n".join(lines) + "\n"


def ship_best(results_path: Path, dest: Path | None = None) -> dict:
    """Write the best constant per terrain of the search in ``results_path`` (its
    ``results.json``) to ``dest`` (default: the package's ``agents.config.best_blind_path``),
    with where it came from: the results file, its command, and the validation courses the
    pick was ranked on. Returns what it wrote. A search walked with the leveling reflex is
    refused: the main job's base action walks without it."""
    results = read_results(results_path)
    if results.get("leveling"):
        raise ValueError(f"{results_path} is a search with the leveling reflex on; ship a "
                         "search without it (the main job's gait has no reflex)")
    terrains = tuple(t for t in TERRAINS if t in results["test"])
    best = best_blind_constants(results_path, terrains)
    payload = {
        "best": best,
        "source": results_json_path(results_path).parent.as_posix(),  # the report
        "command": results.get("command"),
        "chosen_on": {"validation_courses": results["episodes"],
                      "first_seed": VALIDATION_SEED_BASE,
                      "ranking": "mean success, then mean distance"},
        "validation": {t: results["validation_top"][t][0] for t in terrains},
    }
    dest = Path(dest) if dest is not None else best_blind_path()
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest) as tmp:
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
    return payload


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for name, levels in DEFAULT_LEVELS.items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=float, nargs="+",
                            default=list(levels), help=f"{name} action levels in [-1, 1]")
    parser.add_argument("--episodes", type=int, default=6, help="validation courses")
    parser.add_argument("--test-episodes", type=int, default=100)
    parser.add_argument("--terrains", nargs="+", default=list(TERRAINS), choices=TERRAINS)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--leveling", action="store_true",
                        help="walk every course with the env's IMU leveling reflex on")
    parser.add_argument("--course-length", type=float, default=6.0, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, default=None,
                        help="results/blind_baseline, or results/blind_baseline_leveling with "
                             "--leveling (never over the study's baseline by default)")
    parser.add_argument("--ship", action="store_true",
                        help="then write the best constant per terrain to the package's "
                             "agents/data/best_blind.json (the main job's base action)")
    parser.add_argument("--ship-from", type=Path, default=None, metavar="REPORT",
                        help="search nothing: write the package's best_blind.json from this "
                             "earlier search's results.json")
    args = parser.parse_args(argv)
    if args.ship_from is not None:
        if args.ship:
            parser.error("give --ship (after a search) or --ship-from (no search), not both")
        print(json.dumps(ship_best(args.ship_from)["best"]))
        print(f"wrote {best_blind_path().name} from {args.ship_from}")
        return
    levels = {name: tuple(getattr(args, name)) for name in DEFAULT_LEVELS}
    if any(not -1.0 <= v <= 1.0 for values in levels.values() for v in values):
        parser.error("action levels must lie in [-1, 1]")
    if args.episodes < 1 or args.test_episodes < 2 or args.workers < 1:
        parser.error("need --episodes >= 1, --test-episodes >= 2 (an interval needs two) "
                     "and --workers >= 1")
    command = "quadimpact-blind-baseline " + " ".join(
        [f"--{n.replace('_', '-')} " + " ".join(f"{v:g}" for v in levels[n]) for n in levels]
        + [f"--episodes {args.episodes}", f"--test-episodes {args.test_episodes}",
           "--terrains", *args.terrains] + (["--leveling"] if args.leveling else []))
    results = search(tuple(args.terrains), levels, args.episodes, args.test_episodes,
                     args.workers, args.course_length, args.leveling)
    results["command"] = command
    text = markdown(results, command)
    out = args.out or Path("results/blind_baseline_leveling" if args.leveling
                           else "results/blind_baseline")
    write_results(out, results, text, indent=1)
    print(text)
    if args.ship:
        ship_best(out / "results.json")
        print(f"wrote {best_blind_path().name} from {out / 'results.json'}")


if __name__ == "__main__":
    main()
