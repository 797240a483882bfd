"""No-load collection in real PyBullet: no contacts, workspace coverage, metadata, file I/O;
the walking collector's whole episodes and contact mask."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.dataset import load_dataset, save_dataset
from estimator.kinematics import forward_kinematics
from estimator_lab.collect import CollectionConfig, Workspace, collect, swings_only
from estimator_lab.walking import WalkingConfig, collect_walking
from quadenv.env import SETTLE_TIME, step_rates

# One xdist worker for the module: its fixture (6 s of collection) then runs once.
pytestmark = pytest.mark.xdist_group("collect")


@pytest.fixture(scope="module")
def short_dataset():
    # At 1 kHz, the rate its counts assume (the collector's default is the envs' rate).
    return collect(CollectionConfig(seconds=6.0, seed=11), control_hz=1000.0)


def test_hung_collection_reports_no_contacts(short_dataset) -> None:
    # collect() raises on any contact point; the metadata records the check.
    assert short_dataset.metadata["contact_points_seen"] == 0
    assert short_dataset.n_samples == 6000 * 4
    assert short_dataset.metadata["control_rate_hz"] == 1000.0


def test_collector_refuses_data_with_contacts() -> None:
    with pytest.raises(RuntimeError, match="contact points"):
        collect(CollectionConfig(seconds=1.0, seed=0), hang_height=0.3)


def test_collection_covers_the_workspace_and_speeds(short_dataset) -> None:
    feet = forward_kinematics(short_dataset.flat("q"))
    ws = Workspace()
    hist, _, _ = np.histogram2d(
        feet[:, 0], feet[:, 1], bins=(6, 4), range=(ws.x_range, ws.z_range)
    )
    covered = (hist > 0).mean()
    assert covered >= 0.8, f"only {covered:.0%} of the workspace grid visited in 6 s"
    dq = short_dataset.flat("dq")
    for joint in range(2):
        assert dq[:, joint].min() < -2.0 and dq[:, joint].max() > 2.0
    kinds = set(np.unique(short_dataset.kind))
    assert {"swing", "stroke", "excitation", "hold"} <= kinds


def test_collection_is_reproducible() -> None:
    a = collect(CollectionConfig(seconds=0.5, seed=5))
    b = collect(CollectionConfig(seconds=0.5, seed=5))
    np.testing.assert_array_equal(a.arrays["measured_current"], b.arrays["measured_current"])


def test_swings_only_profile_has_no_excitation() -> None:
    data = collect(swings_only(CollectionConfig(seconds=2.0, seed=3)))
    assert set(np.unique(data.kind)) <= {"swing", "stroke", "excitation"}
    # excitation only appears to bring a leg back into the workspace, never by choice
    assert (data.kind == "swing").mean() > 0.4


def test_dataset_file_round_trip_with_metadata(short_dataset, tmp_path) -> None:
    path = tmp_path / "d.npz"
    save_dataset(short_dataset, path)
    loaded = load_dataset(path)
    for key in ("seed", "seconds"):
        assert loaded.metadata["config"][key] == short_dataset.metadata["config"][key]
    for key in ("motor", "noise", "control_rate_hz", "urdf_sha256", "gains"):
        assert loaded.metadata[key] == short_dataset.metadata[key]
    np.testing.assert_array_equal(loaded.arrays["q"], short_dataset.arrays["q"])
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_loading_a_wrong_file_names_the_problem(tmp_path) -> None:
    path = tmp_path / "bad.npz"
    np.savez(path, q=np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match="missing arrays"):
        load_dataset(path)
    with pytest.raises(FileNotFoundError, match="quadimpact-collect"):
        load_dataset(tmp_path / "absent.npz")


def test_walking_collection_keeps_every_tick_and_masks_contact() -> None:
    """Each episode is whole in time (the settle block and every tick of every step, not
    the steps' last sub-blocks), and a usable tick has no contact on its leg nearby."""
    config = WalkingConfig(episodes=2, max_steps=12, terrains=("flat",),
                           mode_weights=(1.0, 0.0, 0.0, 0.0))  # nominal gait: no falls
    data = collect_walking(config)
    ticks_per_step = round(config.control_hz / step_rates(config.control_hz)["policy_hz"])
    whole = round(SETTLE_TIME * config.control_hz) + config.max_steps * ticks_per_step
    for episode in range(config.episodes):
        assert (data.segment[:, 0] == episode).sum() == whole
    # Trotting, each leg is in stance about half the time: free ticks exist, but not all are.
    assert 0.05 < data.usable.mean() < 0.6
    assert np.isfinite(data.arrays["ddq"][data.usable]).all()
    assert np.isfinite(data.body[data.usable]).all()
