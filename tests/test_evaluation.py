"""The calibrated estimator on a seeded set of scenario runs, against PyBullet's forces.

Figures measured at 1 kHz (``RATE``: the scenarios, the calibration and the filter's tick)
on these exact seeded sets with the shipped `extended` model and calibration: paper
experiment (52 contact swings, 52 contact-free swings): recall 1.000, 0 false alarms, delay
median / p95 1 / 1 ms, Spearman 0.949; compliant ground (52 swings): recall 1.000, delay
1 / 2 ms, Pearson 0.984, Spearman 0.980. The floors leave room only for
numeric noise across machines; a change to the model, filter or scenarios that costs
accuracy fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator.ann import load_pretrained
from estimator.pipeline import calibration_path, load_calibration
from estimator_lab.report import (
    GAP_PARTS,
    QUIET_DRIVER,
    Batch,
    Detector,
    detection_metrics,
    force_metrics,
    gap_decomposition,
    per_contact_spearman,
    run_detector,
)
from estimator_lab.scenarios import PRESETS, run_scenario

SEED0 = 300_000  # disjoint from training (0), held-out (1000), calibration (2000), report
RATE = 1000.0  # Hz: the rate these figures were measured at (scenarios and calibrations)


def scenario(seed: int, kind: str, **kwargs):
    """``run_scenario`` at ``RATE``."""
    return run_scenario(seed, kind, control_hz=RATE, **kwargs)

# The accuracy figures are measurements over 13-26 scenario runs each: slow tests (.ci/run's
# slow stage), in one xdist worker (xdist_group) so the module's fixtures run once there. The
# known-answer and tiny-run tests stay in the default run.


@pytest.fixture(scope="module")
def scenario_runs():
    contact = Batch.stack([scenario(SEED0 + i, "contact") for i in range(13)])
    free = Batch.stack([scenario(SEED0 + 500 + i, "free") for i in range(13)])
    return contact, free


@pytest.fixture(scope="module")
def soft_runs():
    return Batch.stack([scenario(SEED0 + 1000 + i, "soft") for i in range(13)])


@pytest.fixture(scope="module")
def calibrated():
    return Detector("calibrated", load_pretrained("extended"),
                    load_calibration(calibration_path("extended", RATE)))


@pytest.mark.slow
@pytest.mark.xdist_group("evaluation_runs")
def test_calibrated_estimator_detects_every_contact_quickly(scenario_runs, calibrated) -> None:
    contact, free = scenario_runs
    metrics = detection_metrics(contact, run_detector(calibrated, contact, "swing"),
                                free, run_detector(calibrated, free, "swing"))
    assert metrics["contact_swings"] >= 50 and metrics["free_swings"] >= 50
    assert metrics["recall"] >= 0.98, metrics
    assert metrics["early_alarms"] == 0, metrics
    assert metrics["false_alarms_per_1000"] <= 20.0, metrics  # at most 1 of 52
    assert metrics["delay_ms_median"] <= 2.0 and metrics["delay_ms_p95"] <= 5.0, metrics


@pytest.mark.slow
@pytest.mark.xdist_group("evaluation_runs")
def test_calibrated_force_tracks_the_true_force(scenario_runs, calibrated) -> None:
    contact, _ = scenario_runs
    metrics = force_metrics(contact, run_detector(calibrated, contact, "continuous"))
    assert metrics["spearman"] >= 0.9, metrics
    assert metrics["contact_state_f1"] >= 0.95, metrics


@pytest.mark.slow
@pytest.mark.xdist_group("evaluation_runs")
def test_calibrated_estimator_on_compliant_ground(soft_runs, scenario_runs, calibrated) -> None:
    """Forces ramp up over milliseconds here: the test of delay and force tracking."""
    _, free = scenario_runs
    metrics = detection_metrics(soft_runs, run_detector(calibrated, soft_runs, "swing"),
                                free, run_detector(calibrated, free, "swing"))
    assert metrics["contact_swings"] >= 50
    assert metrics["recall"] >= 0.98 and metrics["early_alarms"] == 0, metrics
    assert metrics["delay_ms_median"] <= 2.0 and metrics["delay_ms_p95"] <= 4.0, metrics
    force = force_metrics(soft_runs, run_detector(calibrated, soft_runs, "continuous"))
    assert force["spearman"] >= 0.95 and force["pearson"] >= 0.95, force


@pytest.mark.slow
@pytest.mark.xdist_group("evaluation_runs")
def test_paper_preset_false_alarms_on_this_simulator(scenario_runs) -> None:
    """Table I's T_thr = 1 N*cm is far below this simulator's model error: every free swing
    alarms. This pins the reason the calibrated preset exists."""
    from estimator.ukf import paper_params

    contact, free = scenario_runs
    paper = Detector("paper", load_pretrained("paper"), paper_params())
    metrics = detection_metrics(contact, run_detector(paper, contact, "swing"),
                                free, run_detector(paper, free, "swing"))
    assert metrics["false_alarms_per_1000"] > 900.0


@pytest.mark.slow
@pytest.mark.xdist_group("evaluation_runs")
def test_raw_batch_padding_keeps_windows(scenario_runs) -> None:
    contact, _ = scenario_runs
    windows = np.stack([ep.window_ticks for ep in contact.episodes])
    assert np.array_equal(contact.inside.sum(axis=1), windows)


def test_trot_presets_swing_at_trot_speed() -> None:
    for kind in ("trot_contact", "trot_soft", "trot_free"):
        lo, hi = PRESETS[kind].duration
        assert 0.15 <= lo < hi <= 0.30, (kind, lo, hi)
    assert PRESETS["trot_soft"].stiffness == PRESETS["soft"].stiffness
    episode = scenario(SEED0 + 2000, "trot_free")
    assert np.all((episode.swing_ticks >= 150) & (episode.swing_ticks <= 300))
    assert episode.normal_force.max() == 0.0  # the terrain sits below reach


def test_per_contact_spearman_on_a_known_answer() -> None:
    t = np.arange(20.0)
    true = np.zeros((1, 20, 4))
    est = np.zeros((1, 20, 4))
    touching = np.zeros((1, 20, 4), bool)
    touching[0, 5:17, :3] = True
    true[0, :, 0], est[0, :, 0] = t, t ** 3  # monotone: rho 1
    true[0, :, 1], est[0, :, 1] = t, -t  # reversed: rho -1
    true[0, :, 2], est[0, :, 2] = t, 5.0  # constant estimate: skipped
    touching[0, 2:8, 3] = True  # only 6 ticks: skipped
    true[0, :, 3], est[0, :, 3] = t, t
    rhos, n_events = per_contact_spearman(est, true, touching)
    assert n_events == 4
    assert np.allclose(rhos, [1.0, -1.0])
    # Ties and a partial order: rho of [1, 2, 3, 4] against [1, 3, 2, 4] is 0.8.
    touching = np.zeros((1, 4, 4), bool)
    touching[0, :, 0] = True
    true = np.zeros((1, 4, 4))
    est = np.zeros((1, 4, 4))
    true[0, :, 0], est[0, :, 0] = [1, 2, 3, 4], [1, 3, 2, 4]
    rhos, _ = per_contact_spearman(est, true, touching, min_ticks=4)
    assert np.allclose(rhos, [0.8])


def test_gap_decomposition_parts_on_a_tiny_run(calibrated) -> None:
    from estimator_lab.inverse_dynamics import InverseDynamicsModel

    seeds = [SEED0 + 3000, SEED0 + 3001]
    # On the exact state, where inverse dynamics is exact and the parts add up.
    noisy = Batch.stack([scenario(s, "trot_contact", sensors=None) for s in seeds])
    quiet = Batch.stack([scenario(s, "trot_contact", noise=QUIET_DRIVER, sensors=None)
                         for s in seeds])
    out = run_detector(calibrated, noisy, "continuous")
    idm = InverseDynamicsModel()
    try:
        d = gap_decomposition(noisy, quiet, calibrated.model, calibrated.params, idm,
                              out["tf"] - out["tp"])
    finally:
        idm.close()
    assert d["ticks"] > 100
    assert d["check"]["max_abs_dq_difference"] == 0.0  # noise does not act on the physics
    assert d["check"]["max_abs_sum_minus_total_ncm"] < 1e-6
    assert d["check"]["max_abs_total_minus_estimator_ncm"] < 1e-6
    for label in ("filtered", "raw"):
        for joint in ("hip", "knee"):
            r = d[label][joint]
            for key in ("alone_max", "rms"):
                values = np.array([r[key][p] for p in GAP_PARTS])
                assert np.all(np.isfinite(values)) and np.all(values >= 0), (label, joint, r)
            assert np.isfinite(r["total_max"]) and r["total_max"] > 0
            assert sum(r["at_max"].values()) == pytest.approx(r["total_max"], rel=1e-9)
            assert r["total_max"] <= sum(r["alone_max"].values()) + 1e-9
            assert r["alone_max"]["residue"] < 1e-6  # the exact model is exact here
            assert r["alone_max"]["noise"] > 0 and r["alone_max"]["lag"] > 0


@pytest.mark.slow
def test_default_estimator_in_the_swing_lifecycle_at_trot_speed() -> None:
    """``from_pretrained(mode="swing")`` (the body model, the fixed rule there: the state-
    dependent one is calibrated on ticks away from liftoff, where a swing-mode reset starts
    the filter). Measured on these seeds: recall 1.000 of 40, 0 false alarms of 40."""
    from estimator.pipeline import ImpactEstimator

    est = ImpactEstimator.from_pretrained(mode="swing", batch_shape=(10, 4), dt=1.0 / RATE)
    assert est.params.threshold_slopes is None
    assert ImpactEstimator.from_pretrained().params.threshold_slopes is not None
    default = Detector("default", est.model, est.params)
    contact = Batch.stack([scenario(SEED0 + 2000 + i, "trot_contact") for i in range(10)])
    free = Batch.stack([scenario(SEED0 + 2500 + i, "trot_free") for i in range(10)])
    metrics = detection_metrics(contact, run_detector(default, contact, "swing"),
                                free, run_detector(default, free, "swing"))
    assert metrics["contact_swings"] >= 38 and metrics["free_swings"] == 40, metrics
    assert metrics["recall"] >= 0.97, metrics
    assert metrics["false_alarms_per_1000"] <= 25.0, metrics  # at most 1 of 40


def test_scenarios_and_batches_keep_their_rate() -> None:
    """A scenario runs at its ``control_hz``: the same seeded swing in half the ticks at
    500 Hz, its tick kept; a batch's delays are in ms of that tick, and one rate a batch."""
    from estimator_lab.report import ms_to_ticks

    slow = run_scenario(SEED0 + 2000, "trot_free", control_hz=500.0)
    fast = run_scenario(SEED0 + 2000, "trot_free", control_hz=RATE)
    assert slow.time_step == 2e-3 and fast.time_step == 1e-3
    assert np.all(np.abs(2 * slow.swing_ticks - fast.swing_ticks) <= 1)
    assert np.all((slow.swing_ticks >= 75) & (slow.swing_ticks <= 150))
    assert Batch.stack([slow]).dt_ms == 2.0 and Batch.stack([fast]).dt_ms == 1.0
    with pytest.raises(ValueError, match="different ticks"):
        Batch.stack([slow, fast])
    assert ms_to_ticks(10.0, 500.0) == 5 and ms_to_ticks(10.0, RATE) == 10
