"""Atomic file writes: a crash or an error never leaves a half-written file behind."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np


@contextmanager
def atomic_path(path: Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a result file is for everyone to read
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def save_npz(path: Path, compressed: bool = False, **arrays: np.ndarray) -> None:
    """``np.savez`` (or ``savez_compressed``) to ``path`` atomically."""
    writer: Callable[..., None] = np.savez_compressed if compressed else np.savez
    with atomic_path(path, suffix=".npz") as tmp:
        writer(tmp, **arrays)


def write_results(out: Path, payload: dict, text: str, indent: int | None = None) -> None:
    """A report's ``out/results.json`` (``payload``) and ``out/results.md`` (``text``),
    each written atomically."""
    with atomic_path(Path(out) / "results.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=indent))
    with atomic_path(Path(out) / "results.md") as tmp:
        tmp.write_text(text)
