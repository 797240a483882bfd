"""The study's runs kept in git, so a study survives losing its run folders.

A run folder (``agents.training``) holds far more than a study needs again: TensorBoard
logs, every checkpoint, the best policy. The archive (``OUT/runs/NAME/`` of the study's
``--out``, ``results/study/runs`` by default) keeps a folder of the same layout with only::

    config.json, evaluations.json          the run's design and its learning curve
    summary.json, model.zip, vecnormalize.pkl      once finished: its final policy
    checkpoints/ (the newest checkpoint)   while unfinished: where it resumes from
    test/*.json                            its test scores
    timings.json                           time spent in folders not archived: the
                                           training processes (``training_segments``
                                           records, as tb/ is not kept) and the test
                                           scoring of score files that carry no time

``restore`` copies archived runs into a runs folder that lacks them; the study then
resumes as if its folders had never gone. ``recover`` rebuilds archive entries from a
report's ``results.json``, which keeps every finished run's curve and test rows but not
its policy: such a run counts as scored, and has no policy to run again.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from agents.config import CONFIG_FILE, MODEL_FILE, VECNORM_FILE, TrainConfig, save_run_config
from estimator.fileio import atomic_path, read_results
from studies.arms.design import ABLATIONS, cache_file, score_path
from studies.common import TEST_SEED_BASE, training_segments

# (SB3 and torch are imported where needed: the study's driver imports this module.)
ARCHIVE_NAME = "runs"  # the archive: this folder of the study's --out
TIMINGS_FILE = "timings.json"
RECORDS = (CONFIG_FILE, "evaluations.json")
BASELINES = "baselines"  # the baselines' score caches, beside the runs (studies.arms.run)


def run_steps(run: Path) -> int:
    """Env steps a run folder holds: its summary's when finished, else its newest
    checkpoint's (0 without either)."""
    summary = Path(run) / "summary.json"
    if summary.is_file():
        return int(json.loads(summary.read_text())["timesteps"])
    from agents.training import latest_checkpoint  # (SB3 and torch: only when needed)

    checkpoint = latest_checkpoint(run) if Path(run).is_dir() else None
    return checkpoint[2] if checkpoint else 0


def read_timings(run: Path) -> dict:
    """``timings.json`` of a run folder: ``train_segments`` (list) and ``test_seconds``
    (float), both empty/0 without the file."""
    path = Path(run) / TIMINGS_FILE
    timings = json.loads(path.read_text()) if path.is_file() else {}
    return {"train_segments": timings.get("train_segments", []),
            "test_seconds": float(timings.get("test_seconds", 0.0))}


def _copy(source: Path, dest: Path) -> None:
    with atomic_path(dest, suffix=source.suffix) as tmp:
        shutil.copyfile(source, tmp)


def archive_run(run: Path, archive: Path) -> Path | None:
    """Copy what the study needs of ``run`` into ``archive/NAME`` (replacing an older
    entry; an entry further on than ``run`` is left alone). Returns the entry, or None
    when ``run`` holds nothing worth keeping (no checkpoint yet)."""
    from agents.factory import checkpoint_files  # (SB3 and torch: only when needed)

    run = Path(run)
    steps = run_steps(run)
    entry = Path(archive) / run.name
    if steps == 0 or not (run / CONFIG_FILE).is_file():
        return None
    if entry.is_dir() and run_steps(entry) > steps:
        return entry
    finished = (run / "summary.json").is_file()
    files = [run / name for name in RECORDS if (run / name).is_file()]
    files += sorted((run / "test").glob("*.json"))
    if finished:  # (a run recovered from a report has no policy to keep)
        files += [run / "summary.json", *([run / MODEL_FILE, run / VECNORM_FILE]
                                          if has_policy(run) else [])]
    else:
        files += list(checkpoint_files(run, steps))
    staging = entry.with_name(f".{entry.name}.new")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        for source in files:
            _copy(source, staging / source.relative_to(run))
        timings = {"train_segments": run_segments(run),  # a restored run's earlier ones too
                   "test_seconds": read_timings(run)["test_seconds"]}
        (staging / TIMINGS_FILE).write_text(json.dumps(timings, indent=1))
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    # Swap the whole entry at once, so an interrupted archive leaves the old one whole.
    old = entry.with_name(f".{entry.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if entry.exists():
        entry.rename(old)
    staging.rename(entry)
    shutil.rmtree(old, ignore_errors=True)
    return entry


def archive_baselines(runs_dir: Path, archive: Path) -> None:
    """Copy the baselines' score caches of ``runs_dir`` into ``archive/baselines``."""
    for path in sorted((Path(runs_dir) / BASELINES).glob("*.json")):
        _copy(path, Path(archive) / BASELINES / path.name)


def restore_missing(runs_dir: Path, archive: Path) -> None:
    """``restore``, naming what it restored on stderr."""
    restored = restore(runs_dir, archive)
    if restored:
        print(f"restored from {archive}: {', '.join(restored)}", file=sys.stderr)


def restore(runs_dir: Path, archive: Path) -> list[str]:
    """Copy every archived run that ``runs_dir`` lacks into it; returns their names.
    (A run folder already there is left as it is, even when the archive is further on:
    the message says so.)"""
    restored = []
    archive = Path(archive)
    if not archive.is_dir():
        return restored
    for entry in sorted(p for p in archive.iterdir() if p.is_dir()
                        and not p.name.startswith(".")):
        run = Path(runs_dir) / entry.name
        if run.exists():
            if run_steps(entry) > run_steps(run):
                print(f"{run} is behind its archived copy ({run_steps(run):,} against "
                      f"{run_steps(entry):,} steps); move it away to resume from the "
                      "archive", file=sys.stderr)
            continue
        staging = run.with_name(f".{run.name}.restoring")
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(entry, staging)
        staging.rename(run)
        restored.append(entry.name)
    return restored


def recover(report: Path, layouts: dict[str, dict], archive: Path) -> list[str]:
    """Archive entries for the runs in a study report (``results.json``) that the archive
    lacks: their config, summary, learning curve, test scores and timings, without a
    policy; and the baselines' scores (``archive/baselines``, as ``baseline_task`` caches
    them). ``layouts``: each arm's observation layout signature, keyed by channel (the
    report does not keep it). Returns the names written."""
    payload = read_results(report)
    written = []
    course_length = float(payload["design"]["env_kwargs"].get("course_length", 6.0))
    for b in payload["baselines"]:
        path = cache_file(Path(archive) / BASELINES, b["name"], b["terrain"])
        if not path.is_file():
            with atomic_path(path) as tmp:
                tmp.write_text(json.dumps({**b, "course_length": course_length,
                                           "recovered_from": str(report)}))
            written.append(f"{BASELINES}/{path.name}")
    for r in payload["runs"]:
        entry = Path(archive) / r["name"]
        if entry.exists():
            continue
        config = TrainConfig(**r["config"])
        staging = entry.with_name(f".{entry.name}.new")
        shutil.rmtree(staging, ignore_errors=True)
        save_run_config(staging, config, layouts[config.channel],
                        [f"recovered from {report}"])
        steps = r["train"]["timesteps"]
        for name, content in (("summary.json", r["train"]), ("evaluations.json", r["curve"]),
                              (TIMINGS_FILE, {"train_segments": r["train_segments"],
                                              "test_seconds": r["test_seconds"]})):
            (staging / name).write_text(json.dumps(content, indent=1))
        for variant, by_terrain in r["test"].items():
            for terrain, rows in by_terrain.items():
                path = score_path(staging, variant, terrain)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps({
                    "episodes": len(rows), "timesteps": steps, "first_seed": TEST_SEED_BASE,
                    "overrides": ABLATIONS.get(variant, {}), "rows": rows,
                    "recovered_from": str(report)}))
        staging.rename(entry)
        written.append(r["name"])
    return written


def run_segments(run: Path) -> list[dict]:
    """``training_segments`` of every process that trained ``run``: those of folders no
    longer here (``read_timings``), then its own TensorBoard logs'."""
    return read_timings(run)["train_segments"] + training_segments(run)


def has_policy(run: Path) -> bool:
    """Whether a run folder holds its final policy (a recovered run does not)."""
    return (Path(run) / MODEL_FILE).is_file() and (Path(run) / VECNORM_FILE).is_file()


__all__ = ["ARCHIVE_NAME", "archive_baselines", "archive_run", "has_policy", "read_timings",
           "recover", "restore", "restore_missing", "run_segments", "run_steps"]
