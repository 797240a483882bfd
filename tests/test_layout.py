"""The import graph is the architecture: agents -> quadenv -> estimator, the lab
(estimator_lab) on top of them all (it evaluates the shipped policy too), and no arrow back;
the estimator never loads the simulator, and making the env loads neither the lab, the agents
nor torch."""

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
