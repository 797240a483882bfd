"""The in-env evaluation: its metric functions on hand-made tick arrays, and one small run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from estimator.fileio import read_results
from estimator_lab import in_env


def test_confusion_and_f1_known_answer():
    flag = np.array([1, 1, 0, 0, 1], bool)[:, None]
    truth = np.array([1, 0, 1, 0, 1], bool)[:, None]
    counts = in_env.confusion(flag, truth)
    assert counts.tolist() == [[2, 1, 1, 1]]  # TP, FP, FN, TN
    f1, agreement = in_env.f1_agreement(counts[0])
    assert f1 == pytest.approx(2 * 2 / (2 * 2 + 1 + 1))
    assert agreement == pytest.approx(3 / 5)
    assert in_env.f1_agreement(np.array([0, 0, 0, 7])) == (1.0, 1.0)  # no contact either side


def test_free_swing_share_excludes_ticks_near_contact():
    n = 60
    swing = np.zeros((n, 1), bool)
    swing[:40] = True
    truth = np.zeros((n, 1), bool)
    truth[45:] = True  # touchdown at tick 45: ticks 30..44 are within 15 ticks of it
    free = in_env.free_swing(swing, truth, margin=15)
    assert free[:30, 0].all() and not free[30:, 0].any()
    flag = np.zeros((n, 1), bool)
    flag[[5, 35]] = True  # one false alarm in free swing, one near contact (not counted)
    tally = in_env.Tally(control_hz=1000.0)  # 15 ms = 15 ticks
    tally.add(np.repeat(flag, 4, 1), np.zeros((n, 4)), np.repeat(truth, 4, 1) * 10.0,
              np.repeat(swing, 4, 1))
    pooled = tally.summary([0, 1, 2, 3])
    assert pooled["free_swing_ticks"] == 4 * 30
    assert pooled["free_flagged_share"] == pytest.approx(1 / 30)


def test_touchdown_delay_with_a_miss_and_a_skipped_start():
    truth = np.zeros(100, bool)
    truth[0:5] = True      # under way at tick 0: skipped (no touchdown seen)
    truth[20:30] = True    # flagged at 23: 3 ms
    truth[50:55] = True    # never flagged: a miss
    truth[70:80] = True    # flag already up at 70 (from 68): 0 ms
    flag = np.zeros(100, bool)
    flag[[23, 24]] = True
    flag[68:75] = True
    assert in_env.contact_events(truth) == [(0, 5), (20, 30), (50, 55), (70, 80)]
    delays, misses = in_env.touchdown_delays(flag, truth)
    assert delays == [3.0, 0.0] and misses == 1
    # The same ticks at 500 Hz are 2 ms each; the true force at the first flag of each.
    delays, misses = in_env.touchdown_delays(flag, truth, in_env.tick_ms(500.0))
    assert delays == [6.0, 0.0] and misses == 1
    force = np.arange(100.0)
    assert in_env.detection_forces(flag, truth, force) == [23.0, 70.0]


def test_windows_are_times_in_ticks_at_the_rate():
    assert in_env.tick_ms(1000.0) == 1.0 and in_env.tick_ms(500.0) == 2.0
    # 1 kHz keeps the ticks of before the rate was a parameter.
    assert in_env.ms_to_ticks(in_env.FREE_MARGIN_MS, 1000.0) == in_env.FREE_MARGIN == 15
    assert in_env.ms_to_ticks(in_env.MIN_EVENT_MS, 1000.0) == in_env.MIN_EVENT_TICKS == 20
    # Rounded up: the window covers at least its time (15 ms = 7.5 ticks at 500 Hz).
    assert in_env.ms_to_ticks(15.0, 500.0) == 8 and in_env.ms_to_ticks(20.0, 500.0) == 10
    assert in_env.ms_to_ticks(0.1, 500.0) == 1 and in_env.ms_to_ticks(10.0, 240.0) == 3
    for hz in (500.0, 1000.0):
        tally = in_env.Tally(control_hz=hz)
        assert tally.margin * tally.tick_ms >= in_env.FREE_MARGIN_MS
        assert (tally.margin - 1) * tally.tick_ms < in_env.FREE_MARGIN_MS
        assert tally.min_event * tally.tick_ms == in_env.MIN_EVENT_MS
    d = in_env.rate_definitions(500.0)
    assert (d["free_margin_ticks"], d["min_event_ticks"], d["tick_ms"]) == (8, 10, 2.0)


def test_free_swing_margin_at_500_hz():
    # Touchdown at tick 45 at 500 Hz: the 15 ms margin is 8 ticks, so ticks 37..44 are near.
    n = 60
    swing = np.zeros((n, 4), bool)
    swing[:40] = True
    truth = np.zeros((n, 4))
    truth[45:] = 10.0
    tally = in_env.Tally(control_hz=500.0)
    tally.add(np.zeros((n, 4), bool), np.zeros((n, 4)), truth, swing)
    assert tally.summary([0, 1, 2, 3])["free_swing_ticks"] == 4 * 37


def test_model_based_baseline_only_at_a_rate_it_was_calibrated_at():
    """The inverse-dynamics baseline ships calibrations at 500 Hz and 1 kHz; elsewhere the
    grid leaves it out with the reason."""
    for hz in (500.0, 1000.0):
        assert not isinstance(in_env._detector("model_based", in_env.BASELINES["model_based"],
                                               hz), str)
    note = in_env._detector("model_based", in_env.BASELINES["model_based"], 800.0)
    assert isinstance(note, str) and "none at 800 Hz" in note


def _cell(env_id, group, hz, f1_counts, free, flagged):
    pooled = {"confusion": list(f1_counts), "free_swing_ticks": free,
              "free_flagged_ticks": flagged, "touchdowns": 10, "misses": 1,
              "delay_median_ms": 2.0, "delay_p95_ms": 4.0,
              "force_at_detection_median_n": 50.0, "spearman_per_contact_median": 0.9}
    truth = {"pooled": pooled}
    return {"env_id": env_id, "group": group, "control_hz": hz,
            "metrics": {"estimator": {"foot": truth, "leg": truth}}}


def test_side_by_side_pools_counts_and_checks_the_deltas():
    # 500 Hz: TP 95, FP 5, FN 5 -> F1 0.95; 1 kHz: 96/4/4 -> 0.96 (delta -0.01: within).
    a = [_cell("Flat", "zero", 500.0, (95, 5, 5, 100), 1000, 10),
         _cell("Flat", "const(0,0,1)", 500.0, (95, 5, 5, 100), 1000, 10)]
    b = [_cell("Flat", "zero", 1000.0, (96, 4, 4, 100), 1000, 5),
         _cell("Flat", "const(0,0,1)", 1000.0, (96, 4, 4, 100), 1000, 20)]
    table = in_env.side_by_side({500.0: {"cells": a}, 1000.0: {"cells": b}})
    rows = {(r["env_id"], r["group"]): r for r in table["rows"]}
    assert set(rows) == {("Flat", "zero"), ("Flat", "constants"), ("all cells", "all")}
    zero = rows[("Flat", "zero")]
    assert zero["rates"]["500"]["f1_foot"] == pytest.approx(0.95)
    assert zero["deltas"]["1000"]["f1_foot"] == pytest.approx(-0.01)
    assert zero["deltas"]["1000"]["free_flagged_foot"] == pytest.approx(0.005)
    assert zero["deltas"]["1000"]["within_targets"]
    consts = rows[("Flat", "constants")]["deltas"]["1000"]
    assert consts["free_flagged_foot"] == pytest.approx(-0.01) and not consts["within_targets"]
    grid = rows[("all cells", "all")]["rates"]["1000"]
    assert grid["free_flagged_foot"] == pytest.approx(25 / 2000)
    assert "| Flat | zero | 0.950 / 0.960 |" in in_env.side_by_side_table(table)


def test_per_contact_spearman_known_answer():
    truth = np.zeros(80, bool)
    truth[10:30] = True    # 20 ticks: estimate rises with the truth -> rho 1
    truth[40:60] = True    # 20 ticks: estimate falls as the truth rises -> rho -1
    truth[70:75] = True    # too short: ignored
    true_force = np.where(truth, np.arange(80, dtype=float), 0.0)
    est = np.zeros(80)
    est[10:30] = np.arange(20) ** 2
    est[40:60] = -np.arange(20.0)
    rhos, x, y = in_env.per_contact_spearman(est, true_force, truth, min_ticks=20)
    assert rhos == pytest.approx([1.0, -1.0])
    assert x.size == y.size == 40
    assert in_env.spearman(x, y) == pytest.approx(stats.spearmanr(x, y)[0])
    assert in_env.spearman(np.zeros(5), np.arange(5.0)) == 0.0  # constant estimate: no info
    assert in_env.spearman(np.arange(5.0), np.ones(5)) is None  # constant truth: skipped


def test_small_run_writes_files_and_nominal_flat_f1(tmp_path):
    out = tmp_path / "in_env"
    in_env.main(["--terrains", "QuadImpactFlat-v0", "--groups", "zero", "random",
                 "--episodes", "1", "--steps", "120", "--workers", "1", "--out", str(out)])
    data = read_results(out)
    assert "| QuadImpactFlat-v0 | zero |" in (out / "results.md").read_text()
    summary = data["summary"]["QuadImpactFlat-v0"]
    assert set(summary) == {"zero", "random"}
    zero = summary["zero"]["estimator"]["foot"]
    assert zero["pooled"]["f1"] >= 0.9
    assert set(zero) == {"FL", "FR", "HL", "HR", "pooled"}
    assert {"raw", "estimator"} <= set(summary["zero"])
    assert set(summary["zero"]["estimator"]) == {"foot", "leg"}


def test_the_grid_runs_any_estimator_as_the_envs_and_compares_others(tmp_path):
    """``--estimator`` puts a registered estimator in the env, ``--compare`` re-runs others
    on the same readings; the oracle (PyBullet's any-link contact) scores F1 1 on the leg
    truth."""
    out = tmp_path / "grid"
    in_env.main(["--terrains", "QuadImpactFlat-v0", "--groups", "zero", "--episodes", "1",
                 "--steps", "40", "--workers", "1", "--estimator", "oracle", "--compare",
                 "ann-ukf", "--out", str(out)])
    data = read_results(out)
    cell = data["cells"][0]
    assert cell["estimator"] == "oracle" and "ann-ukf" in cell["metrics"]
    assert cell["metrics"]["estimator"]["leg"]["pooled"]["f1"] == 1.0
    assert data["detectors"]["ann-ukf"]["estimator"] == "ann-ukf"
    assert "The env's estimator, oracle" in (out / "results.md").read_text()
    with pytest.raises(SystemExit):
        in_env.main(["--estimator", "nope", "--out", str(out)])


# Seeded floors of the ann-ukf as the env's estimator (default sensors), on courses used
# nowhere else.
# Measured on this seed with the shipped body model (F1 / free swing ticks flagged):
# flat zero 0.972 / 0.0 %, flat random 0.915 / 4.5 %, mixed random 0.883 / 3.8 %; the hung
# model on the same runs: 0.964 / 4.7 %, 0.528 / 84 %, 0.453 / 85 %.
FLOOR_SEED = 4_242_000
ENV_FLOORS = {
    ("QuadImpactFlat-v0", "zero"): {"f1": 0.95, "free_flagged": 0.01},
    ("QuadImpactFlat-v0", "random"): {"f1": 0.88, "free_flagged": 0.07},
    ("QuadImpact-v0", "random"): {"f1": 0.85, "free_flagged": 0.06},
}


@pytest.mark.parametrize(("env_id", "group"), list(ENV_FLOORS))
def test_env_estimator_holds_its_floor_under_any_action(env_id, group):
    # Measured at 1 kHz, the rate of these floors.
    cell = in_env.run_cell(env_id, group, episodes=1, steps=160, first_seed=FLOOR_SEED,
                           control_hz=1000.0, estimator="ann-ukf")
    pooled = cell["metrics"]["estimator"]["foot"]["pooled"]
    floor = ENV_FLOORS[(env_id, group)]
    assert pooled["free_swing_ticks"] > 500
    assert pooled["f1"] >= floor["f1"], pooled
    assert pooled["free_flagged_share"] <= floor["free_flagged"], pooled
    if group == "random":  # the moving body as an input is what makes the difference
        hung = cell["metrics"]["hung"]["foot"]["pooled"]
        assert pooled["free_flagged_share"] <= 0.2 * hung["free_flagged_share"], (pooled, hung)


def test_rerun_reproduces_the_envs_own_estimate():
    # The baselines are re-run on the episode's readings and IMU features; the env's own
    # estimator re-run that way must give the env's flags and forces exactly.
    from estimator import make_estimator

    for hz, name in ((1000.0, "ann-ukf"), (500.0, "ann-ukf"), (500.0, "momentum-observer"),
                     (500.0, "momentum-hybrid")):
        env = in_env._env("QuadImpactFlat-v0", control_hz=hz, estimator=name)
        ep = in_env.run_episode(env, "random", FLOOR_SEED + 1, 40)
        assert ep["q"].shape[0] == 40 * env.unwrapped.ticks_per_step
        flag, force = in_env._rerun(make_estimator(name, hz), ep, ep["q"].shape[0])
        np.testing.assert_array_equal(flag, ep["flag"])
        np.testing.assert_array_equal(force, ep["force"])


def test_event_env_cells_score_the_whole_step_and_the_gait_it_ran():
    # The event env runs a step as sub-blocks and its contact events end swings early: the
    # episode must hold every tick of every step, its swing the one the gait ran.
    from estimator import make_estimator

    env = in_env._env("QuadImpactEventsFlat-v0", control_hz=1000.0,  # the rate measured at
                      estimator="ann-ukf")
    steps = 40
    ep = in_env.run_episode(env, "random", FLOOR_SEED + 1, steps)
    n = ep["q"].shape[0]
    assert n == steps * env.unwrapped.ticks_per_step
    assert ep["swing"].shape == (n, 4) and 0.2 < ep["swing"].mean() < 0.6
    flag, force = in_env._rerun(make_estimator("ann-ukf", 1000.0), ep, n)
    np.testing.assert_array_equal(flag, ep["flag"])
    np.testing.assert_array_equal(force, ep["force"])
    cell = in_env.run_cell("QuadImpactEventsFlat-v0", "const(1,0,0)", episodes=1, steps=80,
                           first_seed=FLOOR_SEED, control_hz=1000.0, estimator="ann-ukf")
    pooled = cell["metrics"]["estimator"]["foot"]["pooled"]
    assert cell["ticks"] == 80 * 25 and pooled["free_swing_ticks"] > 300
    assert pooled["f1"] >= 0.9, pooled


def test_detector_overview_counts_the_random_cells_within_the_any_link_targets():
    def cell(group, counts, flagged):
        c = _cell("QuadImpact-v0", group, 500.0, counts, 1000, flagged)
        c["metrics"]["estimator"]["leg"]["pooled"].update(
            f1=in_env.f1_agreement(np.array(counts))[0], free_flagged_share=flagged / 1000)
        return c

    good = cell("random", (95, 2, 3, 900), 5)
    bad = cell("random", (80, 20, 20, 880), 30)
    zero = cell("zero", (99, 0, 1, 900), 0)
    overview = in_env.detector_overview([good, bad, zero], ["estimator"])["estimator"]
    assert overview["random_cells_within_targets"] == [1, 2]
    assert overview["random_worst_free_leg"] == pytest.approx(0.03)
    assert overview["random_worst_f1_leg"] == pytest.approx(160 / 200)
    assert overview["all"]["cells"] == 3 and overview["random"]["cells"] == 2
    assert "| estimator | " in in_env.overview_table({"estimator": overview}, {})


def test_a_compact_grid_keeps_the_summary_and_the_envs_own_cells():
    cell = _cell("QuadImpact-v0", "random", 500.0, (95, 2, 3, 900), 1000, 5)
    cell["metrics"]["estimator"]["foot"] = {"FL": {}, "pooled": {"f1": 0.9}}
    cell["metrics"]["oracle"] = {"foot": {"pooled": {"f1": 1.0}}}
    payload = {"cells": [cell], "summary": {"QuadImpact-v0": {"random": cell["metrics"]}}}
    small = in_env.compacted(payload)
    assert small["cells"][0]["metrics"] == {"estimator": {
        "foot": {"pooled": {"f1": 0.9}}, "leg": {"pooled": cell["metrics"]["estimator"]["leg"]
                                                ["pooled"]}}}
    assert small["summary"] is payload["summary"] and "oracle" in cell["metrics"]
