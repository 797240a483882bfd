"""MkDocs hook: one API reference page per package, its modules found on disk.

``reference/<package>.md`` is generated at build time with a mkdocstrings block (``:::``)
for the package and for each of its modules, so a module added, moved or renamed shows up
without editing the docs. The package list is the one place the docs name the packages.
"""

from __future__ import annotations

from pathlib import Path

PACKAGES = {
    "estimator": "The method: the torque model, the filter, the impact mapping, logs.",
    "quadenv": "The Gymnasium environments and what they need at run time.",
    "agents": "Stable-Baselines3 training, evaluation and saved policies.",
    "estimator_lab": "The estimator's lab: data collection and evaluation in simulation.",
    "studies": "The research questions: the arms study, baselines, pilots, shipping.",
}


def modules(root: Path, package: str) -> list[str]:
    """Dotted names of the package's modules and subpackages, found on disk, sorted."""
    names: list[str] = []
    for path in (root / package).rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if len(parts) > 1 and not any(part.startswith("_") for part in parts[1:]) \
                and all((root / Path(*parts[:i]) / "__init__.py").is_file()
                        for i in range(1, len(parts))):
            names.append(".".join(parts))
    return sorted(names)


def page(root: Path, package: str, summary: str) -> str:
    lines = [f"# `{package}`", "", summary, ""]
    if not (root / package / "__init__.py").is_file():
        lines += [f"The package `{package}` is not in this tree.", ""]
        return "\n".join(lines)
    lines += [f"::: {package}", "    options:", "      members: false",
              "      show_root_heading: false", ""]
    for name in modules(root, package):
        lines += [f"::: {name}", ""]
    return "\n".join(lines)


def on_files(files, config):
    # (mkdocs imported here: tests/test_docs.py reads PACKAGES without the docs extra)
    from mkdocs.structure.files import File

    root = Path(config.config_file_path).resolve().parent
    for package, summary in PACKAGES.items():
        files.append(File.generated(config, f"reference/{package}.md",
                                    content=page(root, package, summary)))
    return files
