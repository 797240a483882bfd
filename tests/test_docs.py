"""The README is a front door and the docs' links hold (fast; no mkdocs needed).

``mkdocs build --strict`` in ``.ci/run`` checks the built site; these check the sources: the
README's length, that every relative link in README.md and docs/ points to an existing file,
and that every console script is in the README's command table.
"""

from __future__ import annotations

import re
import sys
import unicodedata
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README_MAX_LINES = 250

# [text](target) and ![alt](target); the target up to whitespace or ")"
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def _links(path: Path) -> list[str]:
    """Link targets outside code fences and code spans."""
    targets: list[str] = []
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            targets += LINK.findall(re.sub(r"`[^`]*`", "", line))
    return targets


def _is_relative(target: str) -> bool:
    return not re.match(r"^([a-z][a-z0-9+.-]*:|#|/)", target)


def _generated_pages() -> set[Path]:
    """Pages the docs hooks generate at build time (docs/hooks/api_pages.py)."""
    sys.path.insert(0, str(DOCS / "hooks"))
    try:
        import api_pages
    finally:
        sys.path.pop(0)
    return {DOCS / "reference" / f"{package}.md" for package in api_pages.PACKAGES}


def _resolve_docs_link(page: Path, target: str) -> Path:
    """A docs link as mkdocs resolves it: relative to the page inside docs/, where the
    hooks serve the repository's results/ at results/ (docs/hooks/results_files.py)."""
    site_path = (page.parent.relative_to(DOCS) / target).as_posix()
    parts: list[str] = []
    for part in site_path.split("/"):
        if part == "..":
            assert parts, f"{page}: {target} leaves the docs"
            parts.pop()
        elif part not in ("", "."):
            parts.append(part)
    if parts and parts[0] == "results":
        return ROOT.joinpath(*parts)
    return DOCS.joinpath(*parts)


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines (at most {README_MAX_LINES}): move the detail to "
        "a page under docs/ and link it")


def test_readme_links_exist():
    missing = [t for t in _links(ROOT / "README.md") if _is_relative(t)
               and not (ROOT / t.split("#")[0]).exists()]
    assert not missing, f"README.md links to missing files: {missing}"


def test_docs_links_exist():
    generated = _generated_pages()
    pages = sorted(DOCS.rglob("*.md"))
    assert pages, "no docs pages found"
    missing = []
    for page in pages:
        for target in _links(page):
            if not _is_relative(target):
                continue
            path = _resolve_docs_link(page, target.split("#")[0])
            if not path.exists() and path not in generated:
                missing.append(f"{page.relative_to(ROOT)}: {target}")
    assert not missing, "docs link to missing files:\n" + "\n".join(missing)


def test_docs_includes_exist():
    """Every snippet include (--8<-- "path", from the repository root) names a file."""
    include = re.compile(r'^\s*--8<--\s+"([^"]+)"\s*$', re.MULTILINE)
    missing = [f"{page.relative_to(ROOT)}: {path}"
               for page in sorted(DOCS.rglob("*.md"))
               for path in include.findall(page.read_text(encoding="utf-8"))
               if not (ROOT / path).is_file()]
    assert not missing, "docs include missing files:\n" + "\n".join(missing)


def test_every_console_script_is_in_the_readme_command_table():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))[
        "project"]["scripts"]
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    commands = {m for row in rows for m in re.findall(r"`([^`]+)`", row.split("|")[1])}
    names = {word for command in commands for word in re.findall(r"[\w-]+", command)}
    missing = sorted(set(scripts) - names)
    assert not missing, f"console scripts missing from the README's command table: {missing}"


HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$")
EXPLICIT_ID = re.compile(r"\{[^}]*#([\w-]+)[^}]*\}\s*$")


def _slug(heading: str) -> str:
    """A heading's anchor as Python-Markdown's toc extension makes it (mkdocs' default):
    markup dropped, lower case, punctuation removed, runs of spaces and hyphens to "-"."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    text = re.sub(r"[`*]", "", text)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(page: Path) -> set[str]:
    """The anchors of a page's headings (an attr_list {#id} wins over the slug)."""
    anchors: set[str] = set()
    fenced = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        match = None if fenced else HEADING.match(line)
        if match:
            explicit = EXPLICIT_ID.search(match.group(1))
            anchors.add(explicit.group(1) if explicit else _slug(match.group(1)))
    return anchors


def test_slug_matches_python_markdown():
    assert _slug("The arms study on the ladder (designed, not run)") == (
        "the-arms-study-on-the-ladder-designed-not-run")
    assert _slug("`quadimpact-evaluate` and the [report](x.md)") == (
        "quadimpact-evaluate-and-the-report")


def test_readme_anchors_into_the_docs_exist():
    """mkdocs --strict checks anchors inside the site; the README is not in it."""
    broken = []
    for target in _links(ROOT / "README.md"):
        path, _, anchor = target.partition("#")
        if _is_relative(target) and anchor and path.endswith(".md"):
            if anchor not in _anchors(ROOT / path):
                broken.append(target)
    assert not broken, f"README.md links to headings that do not exist: {broken}"
