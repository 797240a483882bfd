"""MkDocs hook: the env pages are the env classes' docstrings, so the two cannot drift.

A page line ``{{ env_docstring("quadenv.env.QuadImpactEnv") }}`` becomes, at build time, a
table of the Gymnasium IDs registered for that class (read from the registry) followed by
``inspect.getdoc(cls)``: its summary, then its ``## Section`` Markdown (Description, Action
Space, Observation Space, Rewards, ...), as Gymnasium's ``docs/_scripts/gen_mds.py`` renders
its env pages. An import error or an unknown class fails the build.
"""

from __future__ import annotations

import importlib
import inspect
import re

DIRECTIVE = re.compile(r'^\{\{\s*env_docstring\(\s*"([\w.]+)"\s*\)\s*\}\}\s*$', re.MULTILINE)


def _load(path: str) -> type:
    module_name, _, class_name = path.rpartition(".")
    module = importlib.import_module(module_name)
    return getattr(module, class_name)


def registered_ids(cls: type) -> list[tuple[str, dict, int | None]]:
    """(ID, kwargs, max_episode_steps) of every registered ID whose entry point is ``cls``."""
    import gymnasium as gym

    importlib.import_module(cls.__module__.split(".")[0])  # registers the package's IDs
    entry = f"{cls.__module__}:{cls.__qualname__}"
    return [(env_id, dict(spec.kwargs), spec.max_episode_steps)
            for env_id, spec in gym.registry.items() if spec.entry_point == entry]


def render(path: str) -> str:
    """The Markdown of one env class: its registered IDs, then its docstring."""
    cls = _load(path)
    doc = inspect.getdoc(cls)
    if not doc:
        raise ValueError(f"{path} has no docstring to render")
    summary, _, body = doc.partition("\n## ")
    rows = ["| ID | keyword arguments | max_episode_steps |", "|---|---|---|"]
    for env_id, kwargs, steps in registered_ids(cls):
        args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
        rows.append(f"| `{env_id}` | `{args}` | {steps} |")
    if len(rows) == 2:
        raise ValueError(f"no Gymnasium ID is registered for {path}")
    parts = [
        summary.strip(),
        f"**Class** `{cls.__module__}.{cls.__qualname__}` (`help()` shows the same text). "
        "Registered IDs (from Gymnasium's registry):",
        "\n".join(rows),
    ]
    if body:
        parts.append("## " + body)
    return "\n\n".join(parts) + "\n"


def on_page_markdown(markdown: str, page, config, files) -> str:
    return DIRECTIVE.sub(lambda m: render(m.group(1)), markdown)
