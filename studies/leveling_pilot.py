"""Pilot: does the IMU leveling reflex (``quadenv.leveling``) stop the falls on steps?

    python -m studies.leveling_pilot [--episodes 100] [--terrains steps mixed]
                                     [--controllers nominal blind policy]
                                     [--policy RUN [RUN ...]] [--workers 2]
                                     [--out results/leveling]

Issue 14's target of at most 15 % falls on steps is missed by every arm of the study and by
the best blind gait (about a third of the courses end in a fall, mostly ``tilt``). This
pilot runs, on the study's test courses (seeds ``TEST_SEED_BASE + i``), with the env's
leveling off and on, course by course:

* the nominal gait (the blind arm's zero action);
* the best blind constant of each terrain (``results/blind_baseline``);
* the shipped policy (``agents/pretrained``, or the final policy of each run ``--policy``),
  trained without leveling: whether a learned policy keeps its gains with the reflex
  underneath, without retraining.

With several policies, their arms (the channel each was trained on) are also compared
seed by seed (``studies.stats``, as the study does): each arm's mean with and without
the reflex, every arm against the blind one with it on, and each arm's on - off change.
A post-hoc look at the study's policies, not its preregistered test.

The leveling gains are ``LevelingParams``' defaults, chosen on validation courses (seeds
``VALIDATION_SEED_BASE + i``) with the best blind constant on steps. Success, falls and
distance with 95 % bootstrap intervals over courses, and the paired on - off difference
per course. Writes ``results.json`` and ``results.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from collections import Counter
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agents.config import best_blind_constants, load_run_config
from agents.rollout import run_episode
from estimator.fileio import write_results
from quadenv.leveling import LevelingParams
from studies.blind_baseline import run_course
from studies.common import SPAWN, TERRAIN_ENVS, TERRAINS, TEST_SEED_BASE, checkout_results
from studies.stats import arm_interval, bootstrap_interval, compare, report_rng

CONTROLLERS = {"nominal": "nominal gait", "blind": "best blind constant", "policy": None}
_POLICIES: dict[tuple, tuple] = {}  # in a worker: (env, policy) per (terrain, leveling, ...)


def run_policy_course(terrain: str, leveling: bool, seed: int, policy_dir: str,
                      course_length: float = 6.0) -> dict:
    """One episode of the saved policy in ``policy_dir`` with leveling on or off."""
    import torch  # (deferred, with SB3: only a worker running a policy needs them)

    from agents.policy import SavedPolicy

    torch.set_num_threads(1)  # one core per worker, as the study scores
    key = (terrain, leveling, policy_dir, course_length)
    if key not in _POLICIES:
        saved = SavedPolicy(Path(policy_dir), "final")
        env = saved.make_env(TERRAIN_ENVS[terrain], leveling=leveling,
                             course_length=course_length)
        _POLICIES[key] = (env, saved.bind(env))
    env, policy = _POLICIES[key]
    stats = run_episode(env, policy, seed)
    return {"seed": seed, "success": float(stats.success), "fall": float(stats.fall is not None),
            "fall_reason": stats.fall, "distance": stats.distance}


def run_task(terrain: str, controller: str, candidate: list[float] | None, leveling: bool,
             seed: int, policy_dir: str, course_length: float = 6.0) -> dict:
    """One course of one controller, as a plain row: the saved policy in ``policy_dir``
    where ``candidate`` is None, else that constant blind action."""
    if candidate is None:
        row = run_policy_course(terrain, leveling, seed, policy_dir, course_length)
    else:
        row = run_course(terrain, tuple(candidate), seed, course_length, leveling)
        row = {k: row[k] for k in ("seed", "success", "fall", "fall_reason", "distance")}
    return {"terrain": terrain, "controller": controller, "leveling": leveling, **row}


def summarise(rows: list[dict], paired_off: list[dict] | None = None) -> dict:
    out = {"episodes": len(rows),
           "fall_reasons": dict(Counter(r["fall_reason"] for r in rows if r["fall_reason"]))}
    for metric, key in (("success", "success"), ("falls", "fall"), ("distance", "distance")):
        values = np.array([r[key] for r in rows])
        mean, low, high = bootstrap_interval(values)
        out[metric] = {"mean": mean, "low": low, "high": high}
        if paired_off is not None:
            off = np.array([r[key] for r in paired_off])
            mean, low, high = bootstrap_interval(values, paired_with=off)
            out[f"{metric}_change"] = {"mean": mean, "low": low, "high": high}
    return out


def same_policies(policy_dirs: Iterable[Path]) -> list[tuple[str, str]]:
    """Pairs of folders in ``policy_dirs`` whose final models are byte for byte the same
    file (a run and its shipped copy, or one folder passed twice): scored twice, one
    policy would count as two seeds of its arm."""
    from agents.policy import policy_files  # (deferred: SB3 and torch)

    first: dict[str, str] = {}
    pairs = []
    for d in policy_dirs:
        model, _ = policy_files(Path(d), "final")
        digest = hashlib.sha256(model.read_bytes()).hexdigest()
        if digest in first:
            pairs.append((first[digest], str(d)))
        first.setdefault(digest, str(d))
    return pairs


def group_rows(rows: Iterable[dict]) -> dict[tuple[str, str, bool], list[dict]]:
    """Rows by (terrain, controller, leveling), each list in the order given (course
    order, as ``run_pilot`` makes them)."""
    groups: dict[tuple[str, str, bool], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["terrain"], r["controller"], r["leveling"]), []).append(r)
    return groups


def course_outcomes(groups: dict[tuple[str, str, bool], list[dict]], terrain: str,
                    labels: Iterable[str], leveling: bool, key: str) -> list[np.ndarray]:
    """One array of course outcomes (``key`` of each row) per controller label, in course
    order: the per-seed input of ``studies.stats``."""
    return [np.array([r[key] for r in groups.get((terrain, label, leveling), [])])
            for label in labels]


def policy_label(policy_dir: Path) -> str:
    from agents.policy import pretrained_dir  # (deferred: SB3 and torch)

    shipped = Path(policy_dir).resolve() == pretrained_dir().resolve()
    return "shipped policy" if shipped else f"policy {Path(policy_dir).name}"


def run_pilot(terrains: tuple[str, ...], episodes: int, workers: int, blind_baseline: Path,
              policy_dirs: tuple[Path, ...], course_length: float = 6.0,
              controllers: tuple[str, ...] = tuple(CONTROLLERS)) -> dict:
    """The ``controllers`` (keys of ``CONTROLLERS``; "policy": each of ``policy_dirs``)
    with leveling off and on over the same test courses (see the module docstring), as a
    plain dict: the table per terrain/controller, the arms' comparison and every row."""
    constants = best_blind_constants(blind_baseline, terrains) if "blind" in controllers \
        else {}
    # (label, constant action per terrain or None for a policy, policy folder)
    entries = [(CONTROLLERS[c], (lambda t: [0.0, 0.0, 0.0]) if c == "nominal"
                else (lambda t: constants[t]), "") for c in controllers if c != "policy"]
    if "policy" in controllers:
        entries += [(policy_label(d), lambda t: None, str(d)) for d in policy_dirs]
    labels = [e[0] for e in entries]
    if len(set(labels)) != len(labels):
        raise ValueError(f"two controllers share a label: {labels}; pass each policy once")
    duplicates = same_policies(policy_dirs) if "policy" in controllers else []
    if duplicates:
        raise ValueError(f"these folders hold the same final model: {duplicates}; pass each "
                         "policy once")
    tasks = [(t, label, candidate(t), on, TEST_SEED_BASE + i, policy_dir, course_length)
             for t in terrains for label, candidate, policy_dir in entries
             for on in (False, True) for i in range(episodes)]
    start = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=SPAWN) as pool:
        rows = list(pool.map(run_task, *zip(*tasks, strict=True), chunksize=5))
    groups = group_rows(rows)
    table = {}
    for t in terrains:
        for label, candidate, _ in entries:
            off, on = groups[t, label, False], groups[t, label, True]
            table[f"{t}/{label}"] = {"terrain": t, "controller": label,
                                     "candidate": candidate(t), "off": summarise(off),
                                     "on": summarise(on, paired_off=off)}
    policies = {policy_label(d): load_run_config(Path(d))[0].arm for d in policy_dirs} \
        if "policy" in controllers else {}
    provenance = {}
    if len(policy_dirs) == 1 and (policy_dirs[0] / "provenance.json").is_file():
        provenance = json.loads((policy_dirs[0] / "provenance.json").read_text())
    return {"episodes": episodes, "workers": workers, "terrains": list(terrains),
            "controllers": labels, "wall_seconds": time.perf_counter() - start,
            "table": table, "policy_arms": policies,
            "arms": compare_arms(rows, policies, terrains),
            "policy_provenance": provenance, "rows": rows}


def compare_arms(rows: list[dict], policy_arms: dict[str, str], terrains: Iterable[str]
                 ) -> dict:
    """Per terrain, over the policies (controller label -> arm), on success and falls:
    each arm's mean over its seeds with leveling off and on (95 % bootstrap over seeds and
    the shared courses), every other arm against "blind" with leveling on (Welch on the
    seed means, two-sided: post hoc), and each arm's on - off change (paired by seed).
    Empty without policies."""
    if not policy_arms:
        return {}
    by_arm: dict[str, list[str]] = {}
    for label, arm in sorted(policy_arms.items()):
        by_arm.setdefault(arm, []).append(label)
    groups = group_rows(rows)
    out: dict = {}
    for terrain in terrains:
        for metric, key in (("success", "success"), ("falls", "fall")):
            entry = out.setdefault(terrain, {}).setdefault(metric, {})
            for arm, labels in by_arm.items():
                rng = report_rng("leveling", terrain, metric, arm)
                off, on = (course_outcomes(groups, terrain, labels, setting, key)
                           for setting in (False, True))
                entry[arm] = {"policies": labels,
                              "off": arm_interval(off, rng).as_dict(),
                              "on": arm_interval(on, rng).as_dict(),
                              "on - off": compare(on, off, rng, paired=True).as_dict()}
                if arm != "blind" and "blind" in by_arm:
                    blind_on = course_outcomes(groups, terrain, by_arm["blind"], True, key)
                    entry[arm]["minus blind, on"] = compare(on, blind_on, rng).as_dict()
    return out


def _cell(m: dict, signed: bool = False) -> str:
    """A mean with its interval: "0.12 [0.05, 0.20]"."""
    f = "{:+.2f}" if signed else "{:.2f}"
    return f"{f.format(m['mean'])} [{f.format(m['low'])}, {f.format(m['high'])}]"


def markdown(results: dict, command: str) -> str:
    lines = ["# Pilot: the IMU leveling reflex on the study's test courses", "",
             f"`{command}`: {results['episodes']} test courses per terrain (seeds "
             f"{TEST_SEED_BASE}+), each controller with leveling off and on over the same "
             f"courses; gains {LevelingParams()}. Wall time {results['wall_seconds']:.0f} s "
             f"on {results['workers']} "
             f"worker{'s' * (results['workers'] != 1)}. Intervals: 95 % bootstrap over courses; "
             "changes paired by course.", "",
             "| terrain | controller | leveling | success | falls | fall reasons |",
             "|---|---|---|---|---|---|"]
    for row in results["table"].values():
        for setting in ("off", "on"):
            s = row[setting]
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(s["fall_reasons"].items())) or "-"
            lines.append(f"| {row['terrain']} | {row['controller']} | {setting} | "
                         f"{_cell(s['success'])} | {_cell(s['falls'])} | {reasons} |")
    lines += ["", "Change with leveling (on - off, paired by course):", "",
              "| terrain | controller | success | falls | distance (m) |", "|---|---|---|---|---|"]
    for row in results["table"].values():
        s = row["on"]
        lines.append(f"| {row['terrain']} | {row['controller']} | "
                     f"{_cell(s['success_change'], True)} | {_cell(s['falls_change'], True)} | "
                     f"{_cell(s['distance_change'], True)} |")
    lines += arms_markdown(results.get("arms") or {})
    provenance = results.get("policy_provenance") or {}
    if provenance:
        lines += ["", "The shipped policy: " + ", ".join(
            f"{k} {v}" for k, v in provenance.items() if isinstance(v, (str, int, float)))]
    return "\n".join(lines) + "\n"


def arms_markdown(arms: dict) -> list[str]:
    """The ``compare_arms`` section of results.md, or nothing without policies."""
    if not arms:
        return []

    def versus(c: dict | None) -> str:
        if c is None:
            return "-"
        p = "-" if c["t_p"] is None else f"{c['t_p']:.3f}"
        return f"{_cell(c['interval'], True)}, p {p}"

    lines = ["", "Arms of the policies above (post hoc: the study's policies, trained without "
             "the reflex). Means over seeds [95 % bootstrap over seeds, then courses]; on - off "
             "paired by seed (paired t); against blind with leveling on (Welch, two-sided):",
             "", "| terrain | metric | arm | seeds | off | on | on - off | minus blind, on |",
             "|---|---|---|---|---|---|---|---|"]
    for terrain, metrics in arms.items():
        for metric, by_arm in metrics.items():
            for arm, e in by_arm.items():
                lines.append(f"| {terrain} | {metric} | {arm} | {len(e['policies'])} | "
                             f"{_cell(e['off'])} | {_cell(e['on'])} | {versus(e['on - off'])} | "
                             f"{versus(e.get('minus blind, on'))} |")
    return lines


def main(argv: list[str] | None = None) -> None:
    from agents.policy import pretrained_dir  # (deferred: SB3 and torch)

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="test courses per terrain")
    parser.add_argument("--terrains", nargs="+", default=["steps", "mixed"],
                        choices=TERRAINS)
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS),
                        choices=list(CONTROLLERS),
                        help="nominal gait, best blind constant, the policy")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--blind-baseline", type=Path,
                        default=checkout_results("blind_baseline"),
                        help="quadimpact-blind-baseline's report folder (default: the "
                             "checkout's results/blind_baseline)")
    parser.add_argument("--policy", type=Path, nargs="+", default=None,
                        help="run folders, each scored on its final policy (default: the "
                             "shipped policy)")
    parser.add_argument("--out", type=Path, default=Path("results/leveling"))
    parser.add_argument("--course-length", type=float, default=6.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.episodes < 2 or args.workers < 1:
        parser.error("need --episodes >= 2 (an interval needs two) and --workers >= 1")
    policy_dirs = tuple(args.policy or (pretrained_dir(),))
    if "policy" in args.controllers:
        from agents.policy import policy_files  # (deferred: SB3 and torch)

        for run in policy_dirs:
            if not all(f.is_file() for f in policy_files(run, "final")):
                parser.error(f"{run} has no final policy (model and VecNormalize statistics); "
                             "pass a finished run folder")
        for first, second in same_policies(policy_dirs):
            parser.error(f"{first} and {second} hold the same final model (a run and its "
                         "shipped copy?); pass each policy once")
    command = " ".join(["python -m studies.leveling_pilot", f"--episodes {args.episodes}",
                        "--terrains", *args.terrains]
                       + (["--controllers", *args.controllers]
                          if args.controllers != list(CONTROLLERS) else [])
                       + (["--policy", *map(str, args.policy)] if args.policy else [])
                       + ([f"--out {args.out}"] if args.out != Path("results/leveling")
                          else []))
    results = run_pilot(tuple(args.terrains), args.episodes, args.workers, args.blind_baseline,
                        policy_dirs, args.course_length, tuple(args.controllers))
    results["command"] = command
    text = markdown(results, command)
    write_results(args.out, results, text, indent=1)
    print(text)


if __name__ == "__main__":
    main()
