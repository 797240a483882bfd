"""The import graph is the architecture: agents -> quadenv -> estimator, the lab
(estimator_lab) on top of them all (it evaluates the shipped policy too), the research
(studies) above everything, and no arrow back; the estimator never loads the simulator, and
making the env loads neither the lab, the agents nor torch. Between modules, no import
circle, top-level or function-local."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# package -> the first-party packages it may import
ALLOWED = {
    "estimator": set(),
    "quadenv": {"estimator"},
    "estimator_lab": {"quadenv", "estimator", "agents"},  # agents: the shipped policy
    "agents": {"quadenv", "estimator"},
    # The research questions, above the library they use; nothing imports them.
    "studies": {"agents", "quadenv", "estimator", "estimator_lab"},
}
SIMULATOR = {"pybullet", "pybullet_utils", "pybullet_data"}


def imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_packages_import_only_what_the_architecture_allows(package) -> None:
    files = sorted((REPO / package).rglob("*.py"))
    assert files, f"no modules in {package}/"
    forbidden = (set(ALLOWED) - ALLOWED[package] - {package})
    if package == "estimator":
        forbidden |= SIMULATOR  # it runs on a real robot's logs
    for path in files:
        bad = imported_roots(path) & forbidden
        assert not bad, f"{path.relative_to(REPO)} imports {sorted(bad)}"


def test_importing_the_env_loads_neither_the_lab_nor_the_agents() -> None:
    code = ("import sys, gymnasium as gym; env = gym.make('quadenv:QuadImpact-v0'); "
            "env.reset(seed=0); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('estimator_lab', 'agents', 'torch')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_graph(root: Path = REPO, packages=tuple(ALLOWED)) -> dict[str, set[str]]:
    """module -> the first-party modules it imports, anywhere in it (top level, in a
    function, under ``if``): ``import a.b`` is an edge to a.b, ``from a import b`` to a.b
    when that is a module, else to a; relative imports resolved. Each name is resolved to
    the longest first-party module it starts with."""
    files = {module_name(p, root): p for package in packages
             for p in sorted((root / package).rglob("*.py"))}

    def known(name: str) -> str | None:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for module, path in files.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join([*anchor, *([base] if base else [])])
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in files else base
                           for alias in node.names]
            else:
                continue
            edges |= {m for m in map(known, targets) if m is not None and m != module}
        graph[module] = edges
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


def test_no_import_circle_between_modules() -> None:
    """Counting function-local imports too: a deferred import hides a circle from Python,
    not from the design."""
    graph = module_graph()
    assert "studies.arms.run" in graph and "agents.rollout" in graph["agents.evaluate"]
    circles = import_circles(graph)
    assert not circles, "import circles: " + "; ".join(
        " <-> ".join(c) + " (" + ", ".join(f"{m} -> {sorted(graph[m] & set(c))}" for m in c)
        + ")" for c in circles)


def test_the_circle_check_finds_a_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert import_circles(graph) == [["a", "b", "c"]]


def test_what_the_studies_share_imports_no_study() -> None:
    """studies/common.py is the studies' shared base: it imports no sibling in studies."""
    siblings = {m for m in module_graph()["studies.common"] if m.split(".")[0] == "studies"}
    assert not siblings, f"studies/common.py imports {sorted(siblings)}"


MOVED = {"study": "studies.arms", "ship": "studies.ship", "pilots": "studies.pilots",
         "leveling_pilot": "studies.leveling_pilot", "scripted": "studies.scripted",
         "blind_baseline": "studies.blind_baseline"}


def test_the_moved_entry_points_say_where_they_went() -> None:
    """``python -m agents.study`` and the rest (moved to ``studies`` in 0.2.0) exit with
    status 2 and the new command; importing one raises ImportError. (They import nothing
    from studies: ``test_packages_import_only_what_the_architecture_allows``.)"""
    import importlib

    for old, new in MOVED.items():
        out = subprocess.run([sys.executable, "-m", f"agents.{old}", "--help"],
                             capture_output=True, text=True, timeout=120, cwd=REPO)
        assert out.returncode == 2, (old, out.stderr)
        assert f"agents.{old} moved to {new} in 0.2.0: run `python -m {new} ...`" in out.stderr
        with pytest.raises(ImportError, match=f"moved to {new}"):
            importlib.import_module(f"agents.{old}")
