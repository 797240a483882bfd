"""Issue 14's shipped policy: the study's estimated arm's best-validation seed.

    python -m studies.ship [--runs results/study/runs] [--seeds 5] [--episodes 100]
                           [--test-episodes 100] [--workers 2] [--dest agents/pretrained]
                           [--out results/shipped]

``--runs``: the study's run folders, by default its archive in git
(``studies.arms.archive``; the checkout's, whatever the working directory), which keeps
every scored run's final policy and test scores and the baselines' scores. Each finished
seed of the study's estimated arm (``RUNS/estimated-sSEED``) with its final policy at hand
runs it, the one the study scores, on ``--episodes`` validation courses of the mixed course
(seeds ``VALIDATION_SEED_BASE + i``; never a test course). The seed with the best success
(then distance) is copied into ``--dest``, the package's shipped policy, and its test
scores, the study's own (``RUNS/RUN/test/``), are set beside the nominal gait's and the
best blind constant's on the same test courses (``RUNS/baselines/``), with paired
bootstrap intervals of the differences. Writes ``OUT/results.json`` and ``OUT/results.md``.
Refuses while a seed is unfinished or unscored: finish the study first. A seed scored but
without its policy (recovered from a report, ``studies.arms.archive.recover``) is no
candidate, and the report names it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agents.config import CONFIG_FILE, MODEL_FILE, VECNORM_FILE
from estimator.fileio import atomic_path, write_results
from studies.arms.archive import ARCHIVE_NAME, has_policy
from studies.arms.design import STUDY_DEFAULTS, cache_file, cached_score, score_path
from studies.common import SPAWN, TERRAINS, checkout_results
from studies.pilots import score
from studies.stats import bootstrap_interval

SHIPPED_ARM = "estimated"
BASELINES = ("nominal gait", "best blind constant")
# What a shipped policy folder holds: SavedPolicy's files and where they came from.
PROVENANCE_FILE = "provenance.json"


def seed_runs(runs_dir: Path, seeds: int, terrains: tuple[str, ...],
              test_episodes: int) -> list[Path]:
    """The estimated arm's run folders, seeds 0..seeds-1, each trained and scored on
    ``test_episodes`` test courses of ``terrains``, beside the baselines."""
    def scored(run: Path) -> bool:
        """Trained to its planned budget and every test score of its final policy."""
        if not (run / "summary.json").is_file():
            return False
        done = json.loads((run / "summary.json").read_text())["timesteps"]
        planned = json.loads((run / CONFIG_FILE).read_text())["config"]["timesteps"]
        return done >= planned and all(
            cached_score(score_path(run, "policy", t), test_episodes, done) is not None
            for t in terrains)

    runs, missing = [], []
    for seed in range(seeds):
        run = Path(runs_dir) / f"{SHIPPED_ARM}-s{seed}"
        (runs if scored(run) else missing).append(run)
    if missing:
        raise FileNotFoundError(
            f"{', '.join(r.name for r in missing)} in {runs_dir} not trained to its budget "
            "and scored on its final policy: "
            f"on {test_episodes} test courses: finish the study (python -m studies.arms) "
            "or pass fewer --seeds")
    absent = [f"{name} on {t}" for name in BASELINES for t in terrains
              if not cache_file(Path(runs_dir) / "baselines", name, t).is_file()]
    if absent:
        raise FileNotFoundError(f"{runs_dir} has no baseline score for {', '.join(absent)}: "
                                "finish the study first")
    return runs


def validate(runs: list[Path], episodes: int, workers: int) -> dict[str, list[dict]]:
    """Run name -> its final policy's outcome rows on the validation courses."""
    # The final policy, the one the study scored and ship installs (a checkpoint at the
    # same step count was saved before its rollout's update).
    with ProcessPoolExecutor(max(1, min(workers, len(runs))), mp_context=SPAWN) as pool:
        rows = list(pool.map(score, [str(r) for r in runs], ["final"] * len(runs),
                             [episodes] * len(runs)))
    return {run.name: r for run, r in zip(runs, rows, strict=True)}


def best_seed(validation: dict[str, list[dict]]) -> str:
    """The run with the highest validation success, then distance (then the lower seed)."""
    def key(name: str) -> tuple[float, float]:
        rows = validation[name]
        return (np.mean([r["success"] for r in rows]), np.mean([r["distance"] for r in rows]))

    return max(validation, key=key)  # max keeps the first of equals: the lower seed


def test_table(run: Path, runs_dir: Path, terrains: tuple[str, ...]) -> dict[str, dict]:
    """Per terrain: the shipped run's and the baselines' test outcomes (mean with 95 %
    interval) and the paired success and fall differences against each baseline."""
    table = {}
    for terrain in terrains:
        rows = {"policy": json.loads(score_path(run, "policy", terrain).read_text())["rows"]}
        for name in BASELINES:
            rows[name] = json.loads(cache_file(Path(runs_dir) / "baselines", name,
                                               terrain).read_text())["rows"]
        seeds = {name: [r["seed"] for r in r_] for name, r_ in rows.items()}
        if len({json.dumps(s) for s in seeds.values()}) != 1:
            raise ValueError(f"{terrain}: the policy and the baselines ran different test "
                             "courses; rescore the study with one --test-episodes")
        values = {name: {key: np.array([r[key] for r in r_], dtype=float)
                         for key in ("success", "fall", "distance")}
                  for name, r_ in rows.items()}
        entry = {"courses": len(rows["policy"]),
                 "rows": {name: {key: bootstrap_interval(v[key]) for key in v}
                          for name, v in values.items()},
                 "policy minus": {name: {key: bootstrap_interval(values["policy"][key],
                                                                 paired_with=values[name][key])
                                         for key in ("success", "fall")}
                                  for name in BASELINES}}
        table[terrain] = entry
    return table


POLICY_FILES = (MODEL_FILE, VECNORM_FILE, CONFIG_FILE)


def _materialize_links(runs_dir: Path, dest: Path) -> None:
    """Every policy file of a run in ``runs_dir`` that is a link into ``dest`` (the shipped
    run's, see ``_link_to_shipped``) becomes a copy of what it points at, so replacing
    ``dest`` cannot change another run's archived policy."""
    dest = Path(dest).resolve()
    for link in sorted(Path(runs_dir).glob("*/*")):
        if link.name in POLICY_FILES and link.is_symlink() \
                and link.resolve().parent == dest:
            with atomic_path(link, suffix=link.suffix) as tmp:
                shutil.copyfile(link.resolve(), tmp)


def _link_to_shipped(run: Path, dest: Path) -> None:
    """``run``'s policy files become relative links to their copies in ``dest``: the
    repository keeps the shipped policy once (``dest`` is the package data)."""
    for name in POLICY_FILES:
        target = os.path.relpath(Path(dest) / name, Path(run).resolve())
        tmp = run / f".{name}.link"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(target)
        os.replace(tmp, run / name)


def install(run: Path, dest: Path, provenance: dict, which: str = "final",
            archive: Path | None = None) -> None:
    """Copy ``run``'s final policy (``which="best"``: its best on validation,
    ``run/best``) into ``dest`` whole or not at all: it is assembled beside ``dest`` and
    swapped in, so a failure leaves the old policy. Any run's links into ``dest`` (in
    ``run``'s folder of runs, and in ``archive``, the study's archive) first become copies
    again; then, for a final policy, ``run``'s files become links to ``dest``'s (one copy in
    the repository)."""
    dest = Path(dest)
    run = Path(run)
    if dest.exists():
        for runs_dir in {run.parent, *([] if archive is None else [Path(archive)])}:
            _materialize_links(runs_dir, dest)
    staging, old = dest.with_name(dest.name + ".new"), dest.with_name(dest.name + ".old")
    if old.exists() and not dest.exists():  # a swap was cut between its two renames
        old.rename(dest)
    for leftover in (staging, old):
        if leftover.exists():
            shutil.rmtree(leftover)
    staging.mkdir(parents=True)
    for name in POLICY_FILES:
        source = run / name if which == "final" or name == CONFIG_FILE else run / which / name
        shutil.copy2(source, staging / name)
    (staging / PROVENANCE_FILE).write_text(json.dumps(provenance, indent=2))
    if dest.exists():
        dest.rename(old)
    staging.rename(dest)
    if old.exists():
        shutil.rmtree(old)
    if which == "final":
        _link_to_shipped(run, dest)


def _cell(interval: tuple[float, float, float], fmt: str = "{:.2f}") -> str:
    mean, low, high = interval
    return f"{fmt.format(mean)} [{fmt.format(low)}, {fmt.format(high)}]"


def markdown(payload: dict) -> str:
    lines = ["# The shipped policy: the estimated arm's best-validation seed", "",
             f"`{payload['command']}`", "",
             f"Each seed's final policy on {payload['validation_episodes']} validation courses "
             "of the mixed course:", "", "| run | success | falls | distance (m) |",
             "|---|---|---|---|"]
    for name, v in payload["validation"].items():
        mark = " (shipped)" if name == payload["shipped"] else ""
        lines.append(f"| {name}{mark} | {v['success']:.2f} | {v['falls']:.2f} | "
                     f"{v['distance']:.2f} |")
    if payload.get("without_policy"):
        lines += ["", f"Not candidates: {', '.join(payload['without_policy'])}, scored in the "
                  "study but without their policies (lost with their run folders; their "
                  "scores were recovered from the study's report)."]
    lines += ["", f"{payload['shipped']} on the study's test courses (mean [95 % bootstrap "
              "interval over courses]; differences paired course by course):", "",
              "| terrain | policy | success | falls | distance (m) "
              "| shipped minus this row: success | shipped minus this row: falls |",
              "|---|---|---|---|---|---|---|"]
    for terrain, entry in payload["test"].items():
        for name, row in entry["rows"].items():
            diff = entry["policy minus"].get(name)
            lines.append(f"| {terrain} | {name} | {_cell(row['success'])} | "
                         f"{_cell(row['fall'])} | {_cell(row['distance'])} | "
                         f"{_cell(diff['success'], '{:+.2f}') if diff else ''} | "
                         f"{_cell(diff['fall'], '{:+.2f}') if diff else ''} |")
    return "\n".join(lines) + "\n"


def ship(runs_dir: Path, seeds: int, episodes: int, dest: Path, out: Path, workers: int = 2,
         terrains: tuple[str, ...] | None = None, argv: list[str] | None = None,
         test_episodes: int | None = None) -> dict:
    """Choose, install and report the shipped policy; returns what ``results.json`` holds.
    ``terrains``: those the study scored (default: all four); ``test_episodes``: its test
    courses per terrain (default: the study's)."""
    terrains = tuple(terrains or TERRAINS)
    runs = seed_runs(runs_dir, seeds, terrains,
                     test_episodes or STUDY_DEFAULTS["test_episodes"])
    without_policy = [run.name for run in runs if not has_policy(run)]
    runs = [run for run in runs if has_policy(run)]
    if not runs:
        raise FileNotFoundError(f"no seed in {runs_dir} has its final policy "
                                f"({', '.join(without_policy)} have none): nothing to ship")
    rows = validate(runs, episodes, workers)
    chosen = best_seed(rows)
    run = Path(runs_dir) / chosen
    validation = {name: {"success": float(np.mean([r["success"] for r in r_])),
                         "falls": float(np.mean([r["fall"] for r in r_])),
                         "distance": float(np.mean([r["distance"] for r in r_]))}
                  for name, r_ in rows.items()}
    payload = {"command": " ".join(argv) if argv else "python -m studies.ship",
               "shipped": chosen, "validation_episodes": episodes, "validation": validation,
               "timesteps": json.loads((run / "summary.json").read_text())["timesteps"],
               "without_policy": without_policy,
               "test": test_table(run, runs_dir, terrains), "validation_rows": rows}
    install(run, dest, {k: payload[k] for k in ("shipped", "timesteps", "validation_episodes",
                                               "validation")})
    text = markdown(payload)
    write_results(out, payload, text)
    print(text)
    return payload


def main(argv: list[str] | None = None) -> None:
    from agents.policy import pretrained_dir  # (deferred: SB3 and torch)

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, default=checkout_results("study", ARCHIVE_NAME),
                        help="the study's run folders (default: its archive in git, "
                             "results/study/runs of the checkout)")
    parser.add_argument("--test-episodes", type=int, default=None,
                        help="the study's test courses per terrain (default: its default)")
    parser.add_argument("--seeds", type=int, default=5, help="the estimated arm's seeds")
    parser.add_argument("--episodes", type=int, default=100, help="validation courses")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--dest", type=Path, default=None,
                        help="where the policy goes (default: the package's agents/pretrained)")
    parser.add_argument("--out", type=Path, default=Path("results/shipped"))
    parser.add_argument("--terrains", nargs="+", default=None, choices=TERRAINS,
                        help="the terrains the study scored (default: all four)")
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    if min(args.seeds, args.episodes, args.test_episodes or 1) < 1:
        parser.error("--seeds, --episodes and --test-episodes must be at least 1")
    ship(args.runs, args.seeds, args.episodes, args.dest or pretrained_dir(), args.out,
         args.workers, args.terrains, argv=["python -m studies.ship", *argv],
         test_episodes=args.test_episodes)


if __name__ == "__main__":
    main()
