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


def test_the_reports_rows_keep_four_significant_digits_and_every_other_value() -> None:
    rows = [{"controller": "blind", "seed": 1_010_003, "success": True, "level": 7,
             "distance": 4.123456789, "peak_force": 1234.5678, "cost_of_transport": 0.000123456,
             "fall": None}]
    assert ladder.rounded_rows(rows) == [{
        "controller": "blind", "seed": 1_010_003, "success": True, "level": 7,
        "distance": 4.123, "peak_force": 1235.0, "cost_of_transport": 0.0001235, "fall": None}]
    assert ladder.rounded_rows(rows, digits=2)[0]["distance"] == 4.1
    assert rows[0]["distance"] == 4.123456789  # the caller's rows untouched


def test_bad_ladder_arguments_are_refused() -> None:
    with pytest.raises(SystemExit):
        ladder.main(["--levels", "15"])
    with pytest.raises(SystemExit):
        ladder.main(["--kinds", "lava"])
    with pytest.raises(SystemExit):
        ladder.main(["--controllers", "teleport"])


def test_the_blind_search_improves_on_a_bad_start_and_the_ladder_reads_its_pick(
        tmp_path) -> None:
    """CMA-ES over the 12 swing numbers, on validation courses; a start that cannot cross
    level 10's bars (the lowest clearance) is improved on, and quadimpact-ladder acts the
    pick."""
    from studies import ladder_blind

    start = [-1.0, 0.0, 0.0] * 4
    search = ladder_blind.search("bars", 10, False, start, courses=1, generations=2,
                                 population=4, sigma=0.8, workers=1, finalists=2,
                                 recheck_courses=1)
    assert len(search["history"]) == 2 and search["evaluations"] == 8 + 3
    # The recheck: the start point and the two best distinct candidates, on a fresh course.
    finalists = search["finalists"]
    assert [f["start"] for f in finalists] == [True, False, False]
    assert finalists[0]["candidate"] == start
    assert finalists[1]["candidate"] != finalists[2]["candidate"]
    assert finalists[1]["search_score"] >= finalists[2]["search_score"]  # ranked
    assert search["best"] == max(finalists, key=lambda f: f["score"])
    assert finalists[1]["search_score"] == max(h["score"] for h in search["history"])
    assert all(-1.0 <= v <= 1.0 for v in search["best"]["candidate"])
    text = ladder_blind.markdown({"command": "c", "courses": 1, "generations": 2,
                                  "population": 4, "finalists": 2, "recheck_courses": 1,
                                  "wall_seconds": 1.0, "searches": [search]})
    row = next(line for line in text.splitlines() if line.startswith("| bars | 10 | off |"))
    assert f"{finalists[0]['success']:.2f}" in row and f"{search['best']['success']:.2f}" in row
    picks = tmp_path / "picks"
    from estimator.fileio import write_results

    write_results(picks, {"picks": {"bars/10/plain": search["best"]["candidate"]}}, "")
    assert ladder.blind_pick(str(picks), "bars", 10, False) == search["best"]["candidate"]
    assert ladder.run_course("blind", "bars", 10, 1_010_000, str(picks))["searched_pick"]
    assert not ladder.run_course("blind", "bars", 8, 1_010_000, str(picks))["searched_pick"]
    # The scripted gait rides on the level's pick of its reflex setting.
    assert ladder.run_course("scripted-true", "bars", 10, 1_010_000, str(picks))[
        "searched_pick"]
    assert not ladder.run_course("scripted-true+reflex", "bars", 10, 1_010_000,
                                 str(picks))["searched_pick"]
