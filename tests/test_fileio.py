"""Report files: results.json small, results.json.gz large, one reader for both."""

from __future__ import annotations

import json

import pytest

from estimator.fileio import (
    COMPRESS_ABOVE_BYTES,
    RESULTS_JSON,
    RESULTS_JSON_GZ,
    read_results,
    write_results,
)


def test_a_small_report_is_plain_json_and_reads_back(tmp_path) -> None:
    payload = {"rows": [1, 2, 3], "name": "small"}
    path = write_results(tmp_path, payload, "# small\n")
    assert path == tmp_path / RESULTS_JSON
    assert json.loads(path.read_text()) == payload
    assert (tmp_path / "results.md").read_text() == "# small\n"
    assert read_results(tmp_path) == payload
    assert read_results(tmp_path / RESULTS_JSON_GZ) == payload  # either name finds it


def test_a_large_report_is_compressed_reproducibly_and_replaces_the_plain_one(tmp_path) -> None:
    write_results(tmp_path, {"rows": [0]}, "x")
    payload = {"rows": [{"course": i, "success": i % 2 == 0} for i in range(20_000)]}
    assert len(json.dumps(payload)) > COMPRESS_ABOVE_BYTES
    path = write_results(tmp_path, payload, "x")
    assert path == tmp_path / RESULTS_JSON_GZ and not (tmp_path / RESULTS_JSON).exists()
    assert path.stat().st_size < COMPRESS_ABOVE_BYTES
    first = path.read_bytes()
    write_results(tmp_path, payload, "x")
    assert path.read_bytes() == first  # no timestamp inside: no diff when nothing changed
    assert read_results(tmp_path / RESULTS_JSON) == payload
    write_results(tmp_path, {"rows": []}, "x")  # small again: the .gz goes
    assert not path.exists() and read_results(tmp_path) == {"rows": []}


def test_a_missing_report_says_what_to_do(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="run the command that writes it"):
        read_results(tmp_path)
    with pytest.raises(FileNotFoundError):
        read_results(tmp_path / "nowhere" / "other.json")
