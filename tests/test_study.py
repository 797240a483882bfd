"""The impact-channel study end to end on tiny budgets: local processes and a Ray cluster."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from agents.evaluate import evaluate_nominal
from agents.rollout import summarise
from agents.study import run_study, study_configs

TINY = {"hyperparams": {"n_steps": 128, "batch_size": 64, "n_epochs": 2},
        "env_kwargs": {"course_length": 1.5}}


def tiny_configs(seeds: int = 1):
    return study_configs(seeds=seeds, timesteps=256, eval_episodes=1, **TINY)


def check_outputs(out: Path, payload: dict, n_runs: int) -> None:
    runs = payload["runs"]
    assert len(runs) == n_runs
    assert sorted(r["config"]["impact_obs"] for r in runs) == ["estimated", "none", "true"]
    table = payload["table"]
    assert set(table) == {"none", "estimated", "true", "estimated, impact zeroed at test",
                          "nominal gait"}
    # Each arm's row is the mean over its runs of their own final evaluations.
    for run in runs:
        mode = run["config"]["impact_obs"]
        final = run["final"]["policy"]
        assert final["episodes"] == payload["final_episodes"]
        assert table[mode]["success_rate"]["mean"] == pytest.approx(final["success_rate"])
        assert table[mode]["distance_m"]["mean"] == pytest.approx(final["distance_m"])
        # The learning curve is the run's own held-out evaluations, in step order.
        steps = [point["timesteps"] for point in run["curve"]]
        assert steps == sorted(steps) and steps[-1] == run["train"]["timesteps"]
    # The nominal row is the zero action on the same final courses, as evaluated elsewhere.
    first = runs[0]["config"]
    nominal = summarise(evaluate_nominal(
        f"quadenv:{first['env_id']}", payload["final_episodes"],
        difficulty=first["difficulty"], **first["env_kwargs"]))
    assert table["nominal gait"]["distance_m"]["mean"] == pytest.approx(nominal["distance_m"])
    saved = json.loads((out / "results.json").read_text())
    assert saved["table"] == table
    markdown = (out / "results.md").read_text()
    assert f"| nominal gait | {nominal['success_rate']:.2f} +- 0.00 |" in markdown
    assert (out / "learning_curves.png").stat().st_size > 5000


@pytest.mark.slow
def test_study_runs_as_local_processes(tmp_path) -> None:
    payload = run_study(tiny_configs(), tmp_path / "runs", tmp_path / "out", final_episodes=1,
                        workers=2)
    check_outputs(tmp_path / "out", payload, 3)
    # A finished run is not trained again: its summary stays as it was.
    before = (tmp_path / "runs" / "none-s0" / "summary.json").stat().st_mtime_ns
    run_study(tiny_configs()[:1], tmp_path / "runs", tmp_path / "again", final_episodes=1)
    assert (tmp_path / "runs" / "none-s0" / "summary.json").stat().st_mtime_ns == before


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster(tmp_path, monkeypatch):
    """A local Ray head node started for the test (token authentication, as Ray >= 2.61
    requires), stopped afterwards; the test process gets the token to connect."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    port = _free_port()
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
            "RAY_USAGE_STATS_ENABLED": "0"}
    for key, value in auth.items():
        monkeypatch.setenv(key, value)
    env = {**os.environ, **auth}
    # Ray's socket paths must stay under 107 bytes: pytest's tmp_path is too deep.
    temp_dir = tempfile.mkdtemp(prefix="qi-ray-")
    start = subprocess.run(
        [str(ray_cli), "start", "--head", "--port", str(port), "--num-cpus", "2",
         "--include-dashboard", "false", "--object-store-memory", str(200 * 2**20),
         "--temp-dir", temp_dir],
        capture_output=True, text=True, timeout=180, env=env)
    assert start.returncode == 0, start.stderr
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120,
                       env=env)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_study_runs_as_ray_tasks_on_an_existing_cluster(ray_cluster, tmp_path) -> None:
    import ray

    payload = run_study(tiny_configs(), tmp_path / "runs", tmp_path / "out", final_episodes=1,
                        ray_address=ray_cluster)
    check_outputs(tmp_path / "out", payload, 3)
    assert ray.is_initialized()
    assert ray.cluster_resources().get("CPU") == 2.0
