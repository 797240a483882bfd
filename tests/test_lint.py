"""The code passes the linter the project configures (pyproject's ``[tool.ruff]``): a loop
variable a closure does not bind, an unused import, an unsorted import block."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_the_code_passes_ruff() -> None:
    pytest.importorskip("ruff", reason="ruff comes with the dev extra")
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(REPO)],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, (
        f"ruff found problems (run `python -m ruff check --fix .`):\n{result.stdout}"
        f"{result.stderr}")
