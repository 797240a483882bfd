"""Wall time of the README's test command, today's tree against a baseline revision, timed
in one sitting so the machine's load hits both alike.

    python benchmarks/bench_tests.py --baseline REV [--current-runs 3] [--baseline-runs 1]

The baseline is a detached ``git worktree`` of REV in a temporary folder (a clean tree of
that commit), today's one of HEAD (commit first; uncommitted changes are not timed). Each runs
``python -m pytest`` from its own folder with this interpreter, so the cwd's packages are
the ones tested, each with its own ``pyproject.toml`` (today's runs in parallel and leaves
the slow tests out; ``--slow`` also times today's ``-m slow`` stage once). The runs
interleave (current, baseline, current, ...) so a change in load spreads over both. Prints
each run and the medians; writes ``results/bench_tests.{json,md}`` (``--out-dir``).
Target (issue 30): the README's test command at most 40 % of the baseline's.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

from worktrees import REPO, detached, short_revision

from estimator.fileio import write_results

TARGET_RATIO = 0.40
# pytest's last line, "478 passed, 1 skipped in 258.62s (0:04:18)" (with -q: no rules)
SUMMARY = re.compile(r"(\d+ (?:passed|failed).*?) in [\d.]+s")


def time_suite(tree: Path, extra: list[str]) -> dict:
    """One run of ``python -m pytest`` in ``tree``: wall seconds, pytest's summary line, the
    1-minute load average before it."""
    load = os.getloadavg()[0]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           *extra], cwd=tree, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    summary = SUMMARY.findall(done.stdout)
    if done.returncode != 0:
        tail = "\n".join(done.stdout.splitlines()[-30:])
        raise SystemExit(f"the suite failed in {tree} (exit {done.returncode}):\n{tail}")
    return {"seconds": seconds, "summary": summary[-1] if summary else "", "load_1min": load}


def _time_all(trees: dict[str, Path], args) -> tuple[dict[str, list[dict]], dict | None]:
    """The runs in interleaved order (current, baseline, current, ...), then the slow stage."""
    runs: dict[str, list[dict]] = {"current": [], "baseline": []}
    order = ["current"] * args.current_runs
    for i in range(args.baseline_runs):
        order.insert(2 * i + 1, "baseline")
    for which in order:
        run = time_suite(trees[which], [])
        runs[which].append(run)
        print(f"{which:>8}: {run['seconds'] / 60:5.1f} min  {run['summary']}  "
              f"(load {run['load_1min']:.1f})", flush=True)
    slow = time_suite(trees["current"], ["-m", "slow"]) if args.slow else None
    if slow:
        print(f"    slow: {slow['seconds'] / 60:5.1f} min  {slow['summary']}", flush=True)
    return runs, slow


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, metavar="REV",
                        help="the revision to compare against, e.g. d3d59ad")
    parser.add_argument("--current-runs", type=int, default=3)
    parser.add_argument("--baseline-runs", type=int, default=1)
    parser.add_argument("--slow", action="store_true",
                        help="also time today's slow stage (pytest -m slow) once")
    parser.add_argument("--out-dir", type=Path, default=REPO / "results")
    args = parser.parse_args(argv)
    if args.current_runs < 1 or args.baseline_runs < 1:
        parser.error("--current-runs and --baseline-runs must be >= 1")
    head = short_revision("HEAD")
    with detached({"current": "HEAD", "baseline": args.baseline},
                  prefix="bench-tests-") as trees:
        timed = _time_all(trees, args)
    runs, slow = timed
    median = {k: statistics.median(r["seconds"] for r in v) for k, v in runs.items()}
    ratio = median["current"] / median["baseline"]
    verdict = "met" if ratio <= TARGET_RATIO else "missed"
    print(f"median current {median['current'] / 60:.1f} min, baseline "
          f"{median['baseline'] / 60:.1f} min: ratio {ratio:.2f} (target <= {TARGET_RATIO}: "
          f"{verdict})")
    rows = [f"| {which} | {i + 1} | {r['seconds'] / 60:.1f} | {r['load_1min']:.1f} | "
            f"{r['summary']} |" for which, v in runs.items() for i, r in enumerate(v)]
    if slow:
        rows.append(f"| current, `-m slow` | 1 | {slow['seconds'] / 60:.1f} | "
                    f"{slow['load_1min']:.1f} | {slow['summary']} |")
    command = (f"python benchmarks/bench_tests.py --baseline {args.baseline} --current-runs "
               f"{args.current_runs} --baseline-runs {args.baseline_runs}"
               + (" --slow" if args.slow else ""))
    markdown = "\n".join([
        "# The README's test command: today's tree against a baseline, one sitting", "",
        f"`{command}` (current = {head}, baseline = {args.baseline}; "
        f"{os.cpu_count()} cores, {platform.python_version()}; runs interleaved)", "",
        "| tree | run | minutes | load (1 min) before | pytest |", "|---|---|---|---|---|",
        *rows, "",
        f"Median: current {median['current'] / 60:.1f} min, baseline "
        f"{median['baseline'] / 60:.1f} min; current / baseline = {ratio:.2f} "
        f"(target <= {TARGET_RATIO}: {verdict}).", ""])
    write_results(args.out_dir / "bench_tests", {
        "command": command, "current": head, "baseline": args.baseline, "runs": runs,
        "slow": slow, "median_seconds": median, "ratio": ratio, "target": TARGET_RATIO,
        "verdict": verdict}, markdown)
    print(f"wrote {args.out_dir / 'bench_tests'}")


if __name__ == "__main__":
    main()
