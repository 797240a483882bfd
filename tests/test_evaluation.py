"""The calibrated estimator on a seeded set of scenario runs, against PyBullet's forces.

Figures measured on these exact seeded sets with the shipped `extended` model and
calibration: paper experiment (52 contact swings, 52 contact-free swings): recall 1.000,
0 false alarms, delay median / p95 1 / 1 ms, Spearman 0.949; compliant ground (52 swings):
recall 1.000, delay 1 / 2 ms, Pearson 0.984, Spearman 0.980. The floors leave room only for
numeric noise across machines; a change to the model, filter or scenarios that costs
accuracy fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator.ann import load_pretrained
from estimator.pipeline import calibration_path, load_calibration
from estimator_lab.report import (
    Batch,
    Detector,
    detection_metrics,
    force_metrics,
    run_detector,
)
from estimator_lab.scenarios import run_scenario

SEED0 = 300_000  # disjoint from training (0), held-out (1000), calibration (2000), report


@pytest.fixture(scope="module")
def scenario_runs():
    contact = Batch.stack([run_scenario(SEED0 + i, "contact") for i in range(13)])
    free = Batch.stack([run_scenario(SEED0 + 500 + i, "free") for i in range(13)])
    return contact, free


@pytest.fixture(scope="module")
def soft_runs():
    return Batch.stack([run_scenario(SEED0 + 1000 + i, "soft") for i in range(13)])


@pytest.fixture(scope="module")
def calibrated():
    return Detector("calibrated", load_pretrained("extended"),
                    load_calibration(calibration_path("extended")))


def test_calibrated_estimator_detects_every_contact_quickly(scenario_runs, calibrated) -> None:
    contact, free = scenario_runs
    metrics = detection_metrics(contact, run_detector(calibrated, contact, "swing"),
                                free, run_detector(calibrated, free, "swing"))
    assert metrics["contact_swings"] >= 50 and metrics["free_swings"] >= 50
    assert metrics["recall"] >= 0.98, metrics
    assert metrics["early_alarms"] == 0, metrics
    assert metrics["false_alarms_per_1000"] <= 20.0, metrics  # at most 1 of 52
    assert metrics["delay_ms_median"] <= 2.0 and metrics["delay_ms_p95"] <= 5.0, metrics


def test_calibrated_force_tracks_the_true_force(scenario_runs, calibrated) -> None:
    contact, _ = scenario_runs
    metrics = force_metrics(contact, run_detector(calibrated, contact, "continuous"))
    assert metrics["spearman"] >= 0.9, metrics
    assert metrics["contact_state_f1"] >= 0.95, metrics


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


def test_paper_preset_false_alarms_on_this_simulator(scenario_runs) -> None:
    """Table I's T_thr = 1 N*cm is far below this simulator's model error: every free swing
    alarms. This pins the reason the calibrated preset exists."""
    from estimator.ukf import paper_params

    contact, free = scenario_runs
    paper = Detector("paper", load_pretrained("paper"), paper_params())
    metrics = detection_metrics(contact, run_detector(paper, contact, "swing"),
                                free, run_detector(paper, free, "swing"))
    assert metrics["false_alarms_per_1000"] > 900.0


def test_raw_batch_padding_keeps_windows(scenario_runs) -> None:
    contact, _ = scenario_runs
    windows = np.stack([ep.window_ticks for ep in contact.episodes])
    assert np.array_equal(contact.inside.sum(axis=1), windows)
