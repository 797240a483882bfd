"""``quadimpact-ladder``: controllers on the ladder's courses, end to end on a tiny run."""

from __future__ import annotations

import pytest

from estimator.fileio import read_results
from studies import ladder


def test_a_tiny_ladder_run_scores_each_controller_per_level(tmp_path) -> None:
    out = tmp_path / "ladder"
    ladder.main(["--kinds", "bars", "--levels", "0", "14", "--courses", "2",
                 "--controllers", "nominal", "scripted-true", "--workers", "1",
                 "--out", str(out)])
    data = read_results(out)
    nominal = data["summary"]["nominal"]["bars"]
    # Level 0 is flat: the nominal trot crosses it; level 14's bars stop it.
    assert nominal["levels"]["0"]["success"][0] == 1.0
    assert nominal["levels"]["14"]["success"][0] == 0.0
    assert nominal["level_reached"][0] == 0
    assert {r["controller"] for r in data["runs"]} == {"nominal", "scripted-true"}
    assert [r["seed"] for r in data["runs"] if r["controller"] == "nominal"] == \
        [r["seed"] for r in data["runs"] if r["controller"] == "scripted-true"]
    assert (out / "success_bars.png").is_file()
    assert "| nominal | 0 [" in (out / "results.md").read_text()


def test_bad_ladder_arguments_are_refused() -> None:
    with pytest.raises(SystemExit):
        ladder.main(["--levels", "15"])
    with pytest.raises(SystemExit):
        ladder.main(["--kinds", "lava"])
    with pytest.raises(SystemExit):
        ladder.main(["--controllers", "teleport"])
