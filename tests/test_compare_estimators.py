"""``quadimpact-compare-estimators``: every registered estimator on the offline trot-speed
swings, through the protocol, with its cost per tick."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.fileio import read_results
from estimator_lab import compare


def test_a_tiny_comparison_writes_every_estimator_and_the_oracle_is_exact(tmp_path) -> None:
    out = tmp_path / "offline"
    compare.main(["--estimators", "ann-ukf", "oracle", "--trot-contact-episodes", "2",
                  "--trot-soft-episodes", "0", "--trot-free-episodes", "2",
                  "--block-ticks", "3", "--out", str(out)])
    data = read_results(out)
    assert set(data["estimators"]) == {"ann-ukf", "oracle"}
    oracle = data["estimators"]["oracle"]["trot_contact"]
    # The oracle flags the truth itself: every contact at once, no false alarm.
    assert oracle["recall"] == 1.0 and oracle["delay_ms_median"] == 0.0
    assert oracle["false_alarms_per_1000"] == 0.0
    assert all(np.isfinite(v) and v > 0 for v in data["us_per_tick"].values())
    text = (out / "results.md").read_text()
    assert "| ann-ukf | trot_contact |" in text and "--block-ticks 3" in data["command"]


def test_an_estimator_spec_carries_its_options() -> None:
    assert compare.parse_spec("ann-ukf") == ("ann-ukf", {})
    assert compare.parse_spec("ann-ukf:mode=swing,with_std=true") == (
        "ann-ukf", {"mode": "swing", "with_std": True})
    with pytest.raises(ValueError, match="OPTION=VALUE"):
        compare.parse_spec("ann-ukf:swing")
    assert compare.build("ann-ukf:mode=swing", 500.0).inner.impact.mode == "swing"
