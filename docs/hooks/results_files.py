"""MkDocs hook: the pages read their figures from the repository's ``results/``.

* Every image under ``results/`` (the study's run archive aside) joins the site at the same
  path, ``results/...``, so a page links ``../results/study/learning_curves.png`` (relative
  to the page, as for any file of the site) and the image is copied from the one file in
  ``results/``; nothing is duplicated into ``docs/``.
* ``pymdownx.snippets`` includes the generated reports (``--8<-- "results/.../results.md"``,
  paths from the repository root, a missing file fails the build). An included report was
  written to sit beside its own images, and starts at ``#``: inside the include, its
  relative links are rebased onto ``results/...`` and its headings are moved down two
  levels, so its title nests under the page's section.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from markdown import Extension
from markdown.preprocessors import Preprocessor
from mkdocs.structure.files import File

IMAGE_SUFFIXES = {".png", ".svg", ".jpg", ".jpeg", ".gif"}
SKIP = ("results/study/runs/",)  # the run archive: policies and checkpoints, not reports

INCLUDE = re.compile(r'^(?P<indent>[ \t]*)--8<--[ \t]+"(?P<path>results/[^"]+\.md)"[ \t]*$',
                     re.MULTILINE)
BEGIN = re.compile(r"^<!-- results-include (?P<prefix>\S*) -->$")
END = "<!-- results-include-end -->"
LINK = re.compile(r"(\]\()(?P<target>[^)\s]+)")
FENCE = re.compile(r"^\s*(```|~~~)")
HEADING_SHIFT = 2


def _repo_root(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_config(config):
    root = _repo_root(config)
    # snippets' base path from the repository root, wherever mkdocs is started from
    snippets = config.mdx_configs.setdefault("pymdownx.snippets", {})
    snippets["base_path"] = [str(root)]
    config.markdown_extensions.append(_RebaseIncludes())
    return config


def on_files(files, config):
    root = _repo_root(config)
    for path in sorted((root / "results").rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.suffix.lower() in IMAGE_SUFFIXES and not rel.startswith(SKIP):
            files.append(File(rel, str(root), config.site_dir, config.use_directory_urls))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    page_dir = posixpath.dirname(page.file.src_uri)

    def mark(match: re.Match) -> str:
        report_dir = posixpath.dirname(match.group("path"))
        prefix = posixpath.relpath(report_dir, page_dir or ".") + "/"
        return (f"<!-- results-include {prefix} -->\n{match.group(0)}\n{END}")

    return INCLUDE.sub(mark, markdown)


class _RebasePreprocessor(Preprocessor):
    """After snippets: rebase relative links and move headings down inside an include."""

    def run(self, lines: list[str]) -> list[str]:
        out: list[str] = []
        prefix: str | None = None
        fenced = False
        for line in lines:
            begin = BEGIN.match(line.strip())
            if begin:
                prefix, fenced = begin.group("prefix"), False
                continue
            if line.strip() == END:
                prefix = None
                continue
            if prefix is not None:
                if FENCE.match(line):
                    fenced = not fenced
                elif not fenced:
                    if line.startswith("#"):
                        line = "#" * HEADING_SHIFT + line
                    line = LINK.sub(lambda m, p=prefix: m.group(1) + _rebase(p, m.group("target")),
                                    line)
            out.append(line)
        return out


def _rebase(prefix: str, target: str) -> str:
    if re.match(r"^([a-z][a-z0-9+.-]*:|#|/)", target):
        return target
    return posixpath.normpath(prefix + target)


class _RebaseIncludes(Extension):
    def extendMarkdown(self, md) -> None:
        # snippets runs at priority 32; this runs right after it
        md.preprocessors.register(_RebasePreprocessor(md), "results_rebase", 31)
