"""Atomic file writes: a crash or an error never leaves a half-written file behind; a
report's ``results.json`` written and read in one place, and its figures in one writer."""

from __future__ import annotations

import gzip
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


def save_figure(fig, path: Path, dpi: float | None = None) -> None:
    """A matplotlib ``fig`` to the PNG ``path``, atomically and in 256 colours: a third of
    the size of matplotlib's full-colour file for a line plot, so the reports in
    ``results/`` stay within the repository's size budget. ``dpi`` as ``savefig``'s."""
    import io

    from PIL import Image  # matplotlib's own dependency

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"save_figure writes PNG; {path.name!r} does not end in .png")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    image = Image.open(buffer).convert("RGB").quantize(256)
    with atomic_path(path, suffix=".png") as tmp:
        image.save(tmp, format="PNG", optimize=True)


RESULTS_JSON, RESULTS_JSON_GZ = "results.json", "results.json.gz"
# A report's JSON larger than this is written gzip-compressed (per-episode rows compress
# ~10-20x), so generated reports stay small in the repository.
COMPRESS_ABOVE_BYTES = 64 * 1024


def write_results(out: Path, payload: dict, text: str, indent: int | None = None) -> Path:
    """A report's JSON (``payload``) and ``out/results.md`` (``text``), each written
    atomically. The JSON is ``out/results.json``, or ``out/results.json.gz`` when it is
    larger than ``COMPRESS_ABOVE_BYTES``; the other form is removed, so a folder holds one.
    Read it back with ``read_results``. Returns the JSON's path."""
    out = Path(out)
    data = json.dumps(payload, indent=indent).encode()
    name, other = ((RESULTS_JSON_GZ, RESULTS_JSON) if len(data) > COMPRESS_ABOVE_BYTES
                   else (RESULTS_JSON, RESULTS_JSON_GZ))
    with atomic_path(out / name) as tmp:
        # mtime=0: the same payload gives the same bytes (no diff in git when nothing changed)
        tmp.write_bytes(gzip.compress(data, mtime=0) if name == RESULTS_JSON_GZ else data)
    (out / other).unlink(missing_ok=True)
    with atomic_path(out / "results.md") as tmp:
        tmp.write_text(text)
    return out / name


def results_json_path(path: Path) -> Path:
    """The JSON file of a report: ``path`` is the report's folder, or its ``results.json``
    or ``results.json.gz`` (either name finds either form). FileNotFoundError if neither
    exists."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    if not path.is_dir() and path.name not in (RESULTS_JSON, RESULTS_JSON_GZ):
        if path.is_file():
            return path  # another name: the caller's own JSON file
        raise FileNotFoundError(f"{path} not found")
    for name in (RESULTS_JSON, RESULTS_JSON_GZ):
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"no {RESULTS_JSON} or {RESULTS_JSON_GZ} in {folder}: not a "
                            "report folder (run the command that writes it first)")


def read_results(path: Path) -> dict:
    """A report's JSON as written by ``write_results`` (plain or gzip-compressed); ``path``
    as in ``results_json_path``."""
    path = results_json_path(path)
    raw = path.read_bytes()
    return json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
