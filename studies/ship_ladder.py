"""The shipped policy on the terrain ladder (issue 33): of the candidate policies, the one
with the best success on the ladder's validation courses ships.

    python -m studies.ship_ladder --candidates agents/pretrained runs/ppo-events-estimated-s0
                                  [--kind mixed] [--levels 6 7 8 9 10] [--episodes 50]
                                  [--workers 2] [--dest agents/pretrained]
                                  [--out results/shipped/ladder] [--no-install]

Each candidate (a run folder; its best policy on validation, ``RUN/best``, where it kept
one, else its final one) walks ``--episodes`` validation courses of the ladder of
``--kind``: course i at level ``levels[i % len(levels)]``, seed
``VALIDATION_SEED_BASE + FRESH_OFFSET + i``, courses no training run selected its best
policy on (those are ``VALIDATION_SEED_BASE + i``, i < its ``eval_episodes``), and never a
test course. The candidate with the best success (then distance) is copied into ``--dest``,
the package's shipped policy, with its provenance; if that is the shipped policy already,
nothing changes; with ``--no-install`` nothing is installed (the candidates compared on
the shipping rule's courses alone). ``quadimpact-ladder --policy`` then scores the pick on
the unseen test courses. Writes ``OUT/results.json`` and ``OUT/results.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.rollout import VALIDATION_SEED_BASE, success_by_level
from estimator.fileio import write_results
from quadenv.ladder import check_kind, check_level
from studies.arms.archive import ARCHIVE_NAME
from studies.common import checkout_results, run_local

FRESH_OFFSET = 100  # validation courses after every run's model-selection courses
DEFAULT_LEVELS = (6, 7, 8, 9, 10)  # the main job's eval_levels


def validate_candidate(run: str, kind: str, levels: tuple[int, ...], episodes: int
                       ) -> list[dict]:
    """``run``'s policy on the fresh validation courses: one row per course."""
    import torch

    from agents.policy import SavedPolicy
    from agents.rollout import run_episode

    torch.set_num_threads(1)
    saved = SavedPolicy(Path(run))
    env = saved.make_env(ladder=kind)
    policy = saved.bind(env)
    rows = []
    for i in range(episodes):
        level = levels[i % len(levels)]
        stats = run_episode(env, policy, VALIDATION_SEED_BASE + FRESH_OFFSET + i,
                            {"level": level})
        rows.append({"seed": stats.seed, "level": level, "success": float(stats.success),
                     "fall": float(stats.fall is not None), "distance": stats.distance})
    env.close()
    return rows


def summary(rows: list[dict]) -> dict:
    return {"success": float(np.mean([r["success"] for r in rows])),
            "falls": float(np.mean([r["fall"] for r in rows])),
            "distance": float(np.mean([r["distance"] for r in rows])),
            "success_by_level": success_by_level([r["level"] for r in rows],
                                                 [r["success"] for r in rows])}


def markdown(payload: dict) -> str:
    levels = payload["levels"]
    lines = ["# The shipped policy on the ladder", "", f"`{payload['command']}`", "",
             f"Each candidate on {payload['episodes']} fresh validation courses of the "
             f"{payload['kind']} ladder, cycling through levels "
             f"{', '.join(map(str, levels))}; the best success (then distance) ships. "
             + ("The shipped policy was already the best: nothing changed."
                if payload["unchanged"] else
                f"Best: `{payload['shipped']}`; not installed (`--no-install`)."
                if not payload.get("installed", True) else
                f"Shipped: `{payload['shipped']}`."), "",
             "| candidate | success | falls | distance (m) | "
             + " | ".join(f"level {k}" for k in levels) + " |",
             "|---|---|---|---|" + "---|" * len(levels)]
    for name, v in payload["validation"].items():
        kept = payload.get("installed", True) or payload["unchanged"]
        mark = "" if name != payload["shipped"] else " (shipped)" if kept else " (best)"
        lines.append(f"| {name}{mark} | {v['success']:.2f} | {v['falls']:.2f} | "
                     f"{v['distance']:.2f} | "
                     + " | ".join(f"{v['success_by_level'][str(k)]:.2f}" for k in levels)
                     + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    from agents.config import CONFIG_FILE
    from agents.policy import pretrained_dir
    from studies.ship import install

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=Path, nargs="+", required=True,
                        help="run folders (the shipped policy's, agents/pretrained, too)")
    parser.add_argument("--kind", default="mixed")
    parser.add_argument("--levels", type=int, nargs="+", default=list(DEFAULT_LEVELS))
    parser.add_argument("--episodes", type=int, default=50, help="validation courses each")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--dest", type=Path, default=None,
                        help="where the policy goes (default: the package's agents/pretrained)")
    parser.add_argument("--out", type=Path, default=Path("results/shipped/ladder"))
    parser.add_argument("--no-install", action="store_true",
                        help="compare the candidates only: install nothing")
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    try:
        kind = check_kind(args.kind)
        levels = tuple(check_level(k) for k in args.levels)
    except ValueError as error:
        parser.error(str(error))
    if args.episodes < len(levels):
        parser.error("--episodes must give every level at least one course")
    missing = [str(c) for c in args.candidates if not (c / CONFIG_FILE).is_file()]
    if missing:
        parser.error(f"not run folders (no {CONFIG_FILE}): {', '.join(missing)}")
    dest = args.dest or pretrained_dir()
    names = [c.as_posix() for c in args.candidates]
    rows = run_local([(validate_candidate, (name, kind, levels, args.episodes))
                      for name in names], args.workers)
    validation = {name: summary(r) for name, r in zip(names, rows, strict=True)}
    chosen = max(names, key=lambda n: (validation[n]["success"], validation[n]["distance"]))
    run = Path(chosen)
    unchanged = run.resolve() == Path(dest).resolve()
    # "shipped": the pick, installed only where "installed" (the key predates --no-install).
    payload = {"command": "python -m studies.ship_ladder " + " ".join(argv), "kind": kind,
               "levels": list(levels), "episodes": args.episodes,
               "first_seed": VALIDATION_SEED_BASE + FRESH_OFFSET, "shipped": chosen,
               "unchanged": unchanged, "installed": not (unchanged or args.no_install),
               "validation": validation,
               "rows": dict(zip(names, rows, strict=True))}
    if payload["installed"]:
        best = (run / "best").is_dir()
        record = json.loads((run / CONFIG_FILE).read_text())
        install(run, dest, {"shipped": chosen, "which": "best" if best else "final",
                            "argv": record.get("argv"), "selection": payload["command"],
                            "validation": validation},
                which="best" if best else "final",
                archive=checkout_results("study", ARCHIVE_NAME))
    text = markdown(payload)
    write_results(args.out, payload, text)
    print(text)


if __name__ == "__main__":
    main()
