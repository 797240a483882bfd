"""Report files: results.json small, results.json.gz large, one reader for both."""

from __future__ import annotations

import json

import numpy as np
import pytest

from estimator.fileio import (
    COMPRESS_ABOVE_BYTES,
    RESULTS_JSON,
    RESULTS_JSON_GZ,
    read_results,
    save_figure,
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


def line_plot():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0, 3.0), dpi=50)
    ax = fig.subplots()
    for k in range(4):
        ax.plot(range(20), [((i * (k + 1)) % 7) / 7 for i in range(20)], marker="o")
        ax.fill_between(range(20), 0, [k / 8] * 20, alpha=0.15)
    ax.set(xlabel="terrain level", ylabel="success")
    return fig


def test_a_figure_is_a_256_colour_png_a_fraction_of_the_full_colour_size(tmp_path) -> None:
    from PIL import Image

    fig = line_plot()
    save_figure(fig, tmp_path / "plot.png", dpi=100)
    fig.savefig(tmp_path / "full.png", dpi=100)
    with Image.open(tmp_path / "plot.png") as image, Image.open(tmp_path / "full.png") as full:
        assert image.mode == "P" and image.size == full.size == (400, 300)
        assert len(image.getcolors(256)) <= 256
        # the same picture: every pixel within a few levels of the full-colour one
        difference = np.abs(np.asarray(image.convert("RGB"), dtype=int)
                            - np.asarray(full.convert("RGB"), dtype=int))
        assert np.percentile(difference, 99) <= 16
    assert (tmp_path / "plot.png").stat().st_size < 0.6 * (tmp_path / "full.png").stat().st_size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.png", "plot.png"]  # no temp left


def test_a_figure_to_a_name_that_is_not_png_is_refused_and_nothing_written(tmp_path) -> None:
    with pytest.raises(ValueError, match="does not end in .png"):
        save_figure(line_plot(), tmp_path / "plot.pdf")
    assert list(tmp_path.iterdir()) == []
