"""The in-env evaluation: its metric functions on hand-made tick arrays, and one small run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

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
    tally = in_env.Tally()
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
    data = json.loads((out / "results.json").read_text())
    assert "| QuadImpactFlat-v0 | zero |" in (out / "results.md").read_text()
    summary = data["summary"]["QuadImpactFlat-v0"]
    assert set(summary) == {"zero", "random"}
    zero = summary["zero"]["estimator"]["foot"]
    assert zero["pooled"]["f1"] >= 0.9
    assert set(zero) == {"FL", "FR", "HL", "HR", "pooled"}
    assert {"raw", "estimator"} <= set(summary["zero"])
    assert set(summary["zero"]["estimator"]) == {"foot", "leg"}


# Seeded floors of the env's own estimator (default sensors), on courses used nowhere else.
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
    cell = in_env.run_cell(env_id, group, episodes=1, steps=160, first_seed=FLOOR_SEED)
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
    from estimator.pipeline import ImpactEstimator

    env = in_env._env("QuadImpactFlat-v0")
    ep = in_env.run_episode(env, "random", FLOOR_SEED + 1, 40)
    flag, force = in_env._rerun(ImpactEstimator.from_pretrained(batch_shape=(4,)), ep,
                                ep["q"].shape[0])
    np.testing.assert_array_equal(flag, ep["flag"])
    np.testing.assert_array_equal(force, ep["force"])


def test_event_env_cells_score_the_whole_step_and_the_gait_it_ran():
    # The event env runs a step as sub-blocks and its contact events end swings early: the
    # episode must hold every tick of every step, its swing the one the gait ran.
    from estimator.pipeline import ImpactEstimator

    env = in_env._env("QuadImpactEventsFlat-v0")
    steps = 40
    ep = in_env.run_episode(env, "random", FLOOR_SEED + 1, steps)
    n = ep["q"].shape[0]
    assert n == steps * env.unwrapped.ticks_per_step
    assert ep["swing"].shape == (n, 4) and 0.2 < ep["swing"].mean() < 0.6
    flag, force = in_env._rerun(ImpactEstimator.from_pretrained(batch_shape=(4,)), ep, n)
    np.testing.assert_array_equal(flag, ep["flag"])
    np.testing.assert_array_equal(force, ep["force"])
    cell = in_env.run_cell("QuadImpactEventsFlat-v0", "const(1,0,0)", episodes=1, steps=80,
                           first_seed=FLOOR_SEED)
    pooled = cell["metrics"]["estimator"]["foot"]["pooled"]
    assert cell["ticks"] == 80 * 25 and pooled["free_swing_ticks"] > 300
    assert pooled["f1"] >= 0.9, pooled
