"""The torque ANN: numpy inference equals torch, file checks, shipped model accuracy."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from estimator.ann import (
    INPUT_SETS,
    PAPER_HIDDEN,
    accuracy,
    load_model,
    load_pretrained,
    make_inputs,
)
from estimator.train import TrainConfig, build_mlp, export, train
from estimator_lab.collect import CollectionConfig, collect, swings_only, wide_range

STATS = {
    "input_mean": np.array([0.1, 1.2, 0.0, 0.0]),
    "input_std": np.array([0.5, 0.4, 2.0, 2.5]),
    "output_mean": np.array([0.2, 0.3]),
    "output_std": np.array([1.5, 0.5]),
}
META = {"input_names": list(INPUT_SETS["paper"]), "motor": {"torque_constant": 0.08,
                                                            "gear_ratio": 9.0}}


def torch_reference(mlp, x: np.ndarray) -> np.ndarray:
    xn = torch.as_tensor((x - STATS["input_mean"]) / STATS["input_std"], dtype=torch.float64)
    with torch.no_grad():
        out = mlp.double()(xn).numpy()
    return out * STATS["output_std"] + STATS["output_mean"]


def test_numpy_inference_equals_torch_single_and_batched(rng) -> None:
    torch.manual_seed(0)
    mlp = build_mlp(4, PAPER_HIDDEN)
    model = export(mlp, STATS, META)
    batch = rng.normal(0, 1, (4096, 4))
    np.testing.assert_allclose(model.predict_current(batch), torch_reference(mlp, batch),
                               atol=1e-6)
    single = batch[7]
    assert model.predict_current(single).shape == (2,)
    np.testing.assert_allclose(model.predict_current(single), torch_reference(mlp, single),
                               atol=1e-6)
    envs = batch[:64].reshape(16, 4, 4)
    np.testing.assert_allclose(model.predict_current(envs).reshape(64, 2),
                               torch_reference(mlp, batch[:64]), atol=1e-6)
    np.testing.assert_allclose(model.predict_torque(single),
                               model.predict_current(single) * 0.72, rtol=1e-12)


def test_model_file_round_trip(tmp_path) -> None:
    model = export(build_mlp(4, (8, 8)), STATS, META)
    path = tmp_path / "m.npz"
    model.save(path)
    loaded = load_model(path, expect_inputs=INPUT_SETS["paper"])
    x = np.ones((3, 4))
    np.testing.assert_array_equal(loaded.predict_current(x), model.predict_current(x))


def test_mismatched_model_file_names_file_and_mismatch(tmp_path) -> None:
    model = export(build_mlp(4, (8, 8)), STATS, META)
    path = tmp_path / "broken.npz"
    model.save(path)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["w1"] = np.zeros((5, 8))  # layer 1 should be (8, 8)
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"broken\.npz.*layer 1"):
        load_model(path)
    model.save(path)
    with pytest.raises(ValueError, match=r"broken\.npz.*do not match"):
        load_model(path, expect_inputs=INPUT_SETS["extended"])
    arrays["w1"] = np.zeros((8, 8))
    arrays["metadata"] = np.array(json.dumps({"input_names": ["a", "b"], "motor": {}}))
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"broken\.npz.*input_names"):
        load_model(path)


def test_wrong_input_shape_raises() -> None:
    model = export(build_mlp(4, (8,)), STATS, META)
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        model.predict_current(np.zeros((10, 6)))


def test_training_learns_from_a_small_dataset() -> None:
    data = collect(CollectionConfig(seconds=4.0, seed=21))
    model, summary = train(
        data, TrainConfig(inputs="extended", max_epochs=30, patience=30, batch_size=256, seed=0),
        log=lambda _: None,
    )
    variance = data.flat("current").var(axis=0).mean()
    assert summary["validation"]["mse_true"] < 0.2 * variance
    assert model.metadata["input_names"] == list(INPUT_SETS["extended"])


def fresh_heldout(name: str):
    """8 s of fresh swings (a seed used by no shipped model or report) collected as the
    model's own held-out set was: ``paper`` and ``extended`` on the exact state with a
    one-tick acceleration, ``body`` through the env's sensors over the env's wide range; at
    1 kHz, the rate of every shipped model's data and reported figures."""
    config = swings_only(CollectionConfig(seconds=8.0, seed=777))
    if name == "body":
        return collect(swings_only(wide_range(config)), control_hz=1000.0)
    return collect(config, sensors=None, accel_window=1, control_hz=1000.0)


@pytest.mark.slow  # a measurement: 8 s of fresh swings per model, collected in PyBullet
@pytest.mark.parametrize("name", ["paper", "extended", "body"])
def test_shipped_model_meets_its_reported_accuracy(name) -> None:
    model = load_pretrained(name)
    reported = model.metadata["training_summary"]["heldout"]
    measured = accuracy(model, fresh_heldout(name), model.metadata["input_set"])
    # A fresh 8 s sample of swings scatters around the 30 s held-out figure; 1.5x bounds it.
    assert measured["mse_true"] <= 1.5 * reported["mse_true"], (measured, reported)
    assert measured["p99_abs_true"] <= 1.5 * reported["p99_abs_true"]
    assert model.metadata["dataset"]["sha256"]
    assert model.metadata["motor"]["gear_ratio"] > 0


def test_make_inputs_stacks_state() -> None:
    x = make_inputs(np.zeros((4, 2)), np.ones((4, 2)), np.full((4, 2), 2.0))
    assert x.shape == (4, 6) and x[0, 2] == 1.0 and x[0, 5] == 2.0


def test_installed_wheel_finds_urdf_and_models(tmp_path) -> None:
    """Build the wheel, install it elsewhere, and resolve the assets from the installed copy."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    wheel_dir, site = tmp_path / "wheel", tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(wheel_dir), str(root)], check=True)
    wheel = next(wheel_dir.glob("*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True)
    code = ("import quadenv.robot as r, estimator.ann as a; "
            "print(r.urdf_path()); print(a.pretrained_path('paper')); a.load_pretrained()")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=tmp_path, env={"PYTHONPATH": str(site), "PATH": ""})
    urdf, model = out.stdout.split()[-2:]
    assert urdf.startswith(str(site)) and urdf.endswith("quadruped.urdf")
    assert model.startswith(str(site))
