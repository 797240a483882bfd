"""What the repository keeps: generated reports within a size budget (the study's run
archive aside), no file twice (the shipped policy is the one copy of its run, which
links to it), and shipping a new policy never changes another run's archived files."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# The studies' run archives (the arms study's two designs), kept in git by design.
RUN_ARCHIVES = ("results/study/runs/", "results/study_ladder/runs/")
REPORTS_BUDGET_BYTES = 3 * 1024 * 1024
REPORT_FILE_BUDGET_BYTES = 300 * 1024


def tracked_files() -> list[Path]:
    """The files git tracks (symlinks as links), or skip outside a checkout."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                             check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [REPO / name for name in out.decode().split("\0") if name]


def test_generated_reports_stay_within_their_size_budget() -> None:
    reports = [p for p in tracked_files()
               if p.relative_to(REPO).as_posix().startswith("results/")
               and not p.relative_to(REPO).as_posix().startswith(RUN_ARCHIVES)
               and not p.is_symlink()]
    assert reports, "no tracked reports under results/"
    sizes = {p.relative_to(REPO).as_posix(): p.stat().st_size for p in reports}
    too_big = {name: size for name, size in sizes.items() if size > REPORT_FILE_BUDGET_BYTES}
    assert not too_big, (f"reports over {REPORT_FILE_BUDGET_BYTES // 1024} KB: {too_big}; "
                         "write_results compresses large JSON, keep images small")
    total = sum(sizes.values())
    assert total <= REPORTS_BUDGET_BYTES, (
        f"results/ holds {total / 2**20:.2f} MB of reports (run archive aside), over the "
        f"{REPORTS_BUDGET_BYTES / 2**20:.0f} MB budget; the largest: "
        f"{sorted(sizes.items(), key=lambda kv: -kv[1])[:5]}")


def test_no_file_is_kept_twice() -> None:
    by_digest: dict[str, list[str]] = {}
    for path in tracked_files():
        if path.is_symlink() or not path.is_file() or path.stat().st_size == 0:
            continue  # a link is a pointer; empty markers (py.typed) are alike by nature
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        by_digest.setdefault(digest, []).append(path.relative_to(REPO).as_posix())
    copies = [names for names in by_digest.values() if len(names) > 1]
    assert not copies, f"byte-identical copies (keep one, link the other): {copies}"


def test_the_shipped_policy_links_resolve_into_the_package() -> None:
    links = [p for p in tracked_files() if p.is_symlink()]
    for link in links:
        assert link.resolve().is_file(), f"{link} points at nothing"
        assert REPO in link.resolve().parents, f"{link} points outside the repository"


def _run(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True)
    for name in ("model.zip", "vecnormalize.pkl", "config.json"):
        (folder / name).write_text(f"{text} {name}")
    return folder


def test_shipping_links_the_run_and_keeps_the_previous_run_whole(tmp_path) -> None:
    from studies.ship import install

    runs, dest = tmp_path / "runs", tmp_path / "pretrained"
    first, second = _run(runs / "estimated-s0", "s0"), _run(runs / "estimated-s1", "s1")
    install(first, dest, {"shipped": "estimated-s0"})
    assert (first / "model.zip").is_symlink()
    assert (dest / "model.zip").read_text() == "s0 model.zip"
    install(second, dest, {"shipped": "estimated-s1"})
    assert (dest / "model.zip").read_text() == "s1 model.zip"
    assert (second / "config.json").is_symlink()
    for name in ("model.zip", "vecnormalize.pkl", "config.json"):  # s0 is its own again
        assert not (first / name).is_symlink()
        assert (first / name).read_text() == f"s0 {name}"
    install(second, dest, {"shipped": "estimated-s1"})  # shipping the same run again
    assert (second / "model.zip").read_text() == "s1 model.zip"
