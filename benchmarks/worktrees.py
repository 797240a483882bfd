"""Clean trees of git revisions for the benchmarks that time today's code against a
baseline's (``bench_tests``, ``bench_training``, ``bench_env``): detached ``git worktree``s in
a temporary folder, removed after.

    with detached({"baseline": "d3d59ad"}) as trees:
        subprocess.run([...], cwd=trees["baseline"], env={"PYTHONPATH": str(trees[...])})
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def import_this_tree() -> None:
    """Puts this checkout first on ``sys.path``, so a benchmark run as a script times this
    tree's packages, not those of wherever the venv's editable install points."""
    if sys.path[:1] != [str(REPO)]:
        sys.path.insert(0, str(REPO))


def checkout(revision: str, into: Path) -> Path:
    """A clean tree of ``revision`` at ``into`` (a detached git worktree: the tests that
    read the checkout's git index find one)."""
    subprocess.run(["git", "worktree", "add", "--detach", str(into), revision], cwd=REPO,
                   capture_output=True, check=True)
    return into


def remove(tree: Path) -> None:
    """Removes a worktree ``checkout`` made (and git's record of it)."""
    subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO,
                   capture_output=True)


def short_revision(revision: str = "HEAD") -> str:
    """``revision``'s abbreviated commit hash (raises ``CalledProcessError`` if unknown)."""
    return subprocess.run(["git", "rev-parse", "--short", f"{revision}^{{commit}}"], cwd=REPO,
                          capture_output=True, text=True, check=True).stdout.strip()


def is_revision(source: str) -> bool:
    """Whether ``source`` names a commit of this repository (not, say, a folder path)."""
    done = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{source}^{{commit}}"],
                          cwd=REPO, capture_output=True)
    return done.returncode == 0


@contextlib.contextmanager
def detached(revisions: dict[str, str], prefix: str = "bench-") -> Iterator[dict[str, Path]]:
    """``{name: tree}``: a detached worktree of each ``{name: revision}`` in one temporary
    folder, all removed on exit (also on an error, and on SIGTERM, which raises
    ``SystemExit`` meanwhile)."""

    def stop(signum, frame):
        raise SystemExit(f"stopped by signal {signum}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
            trees: dict[str, Path] = {}
            try:
                for name, revision in revisions.items():
                    trees[name] = checkout(revision, Path(tmp) / name)
                yield trees
            finally:
                for tree in trees.values():
                    remove(tree)
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_child(script: Path, tree: Path, extra: list[str]) -> dict:
    """``script`` (today's copy) run with ``tree``'s code (cwd and ``PYTHONPATH`` at it):
    its last stdout line as JSON, with the 1-minute load average before it under
    ``"load_1min"``; ``SystemExit`` with the child's stderr if it fails."""
    load = os.getloadavg()[0]
    done = subprocess.run([sys.executable, str(script), *extra], cwd=tree,
                          env={**os.environ, "PYTHONPATH": str(tree)},
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"the timed run failed in {tree} (exit {done.returncode}):\n"
                         f"{done.stderr[-3000:]}")
    return {**json.loads(done.stdout.strip().splitlines()[-1]), "load_1min": load}
