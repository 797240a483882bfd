"""The benchmarks' pure pieces: argument parsing, run order, summaries, the worktree helper and
the Minitaur shims (no timing)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # the benchmarks import each other as scripts

import bench_env  # noqa: E402
import bench_training  # noqa: E402
import worktrees  # noqa: E402
from env_child import case_name  # noqa: E402


def test_bench_training_arguments() -> None:
    args = bench_training.parse_args(["--baseline", "d3d59ad", "--also-vec-env", "dummy"])
    assert (args.baseline, args.pairs, args.rollouts, args.n_steps) == (
        "d3d59ad", 3, None, None)
    assert args.also_vec_env == ["dummy"] and not args.layouts
    assert bench_training.parse_args([]).layouts  # the layouts table, as before
    with pytest.raises(SystemExit):
        bench_training.parse_args(["--baseline", "HEAD", "--pairs", "0"])
    with pytest.raises(SystemExit):
        bench_training.parse_args(["--rollouts", "0"])


def test_bench_training_interleaves_and_takes_ratios_to_the_baseline() -> None:
    assert bench_training.rotation(2, ["current", "baseline"]) == [
        "current", "baseline", "current", "baseline"]
    settings = {"n_envs": 2}

    def run(rate: float, cpu: float) -> dict:
        return {"steps_per_s": rate, "collect_steps_per_s": rate, "cpu_ms_per_step": cpu,
                "sim_dt_s": 0.025, "settings": settings}

    summary = bench_training.summarise_comparison({
        "current": [run(300, 2.0), run(200, 3.0), run(250, 2.5)],
        "baseline": [run(100, 5.0), run(150, 4.0), run(125, 4.5)]})
    assert summary["current"]["steps_per_s"] == 250
    assert summary["current"]["vs_baseline"] == pytest.approx(2.0)
    assert summary["current"]["realtime_factor"] == pytest.approx(250 * 0.025)
    assert summary["current"]["cpu_vs_baseline"] == pytest.approx(2.5 / 4.5)
    assert summary["baseline"]["vs_baseline"] == 1.0


def test_bench_env_arguments_take_a_revision_or_a_folder(tmp_path) -> None:
    assert bench_env.parse_args(["--baseline", "HEAD"]).baseline == "HEAD"
    assert bench_env.parse_args(["--baseline", str(tmp_path)]).baseline == str(tmp_path)
    with pytest.raises(SystemExit):
        bench_env.parse_args(["--baseline", "no-such-revision-or-folder"])
    with pytest.raises(SystemExit):
        bench_env.parse_args(["--steps", "5"])


def test_bench_env_ratios_to_the_baseline_and_minitaur() -> None:
    def child(seconds: dict[str, float], dt: float) -> dict:
        return {**{case: {"s_per_step": s, "sim_dt_s": dt} for case, s in seconds.items()},
                "load_1min": 1.0}

    v0 = case_name("QuadImpact-v0", "zero")
    factors = bench_env.realtime_factors({
        "current": [child({v0: 0.001}, 0.025), child({v0: 0.003}, 0.025)],
        "baseline": [child({v0: 0.005}, 0.025)],
        "minitaur": [child({"Minitaur/zero": 0.01, "Minitaur/random": 0.01}, 0.01)]})
    assert factors["current"][v0] == pytest.approx(12.5)  # 25 ms over the median 2 ms
    lines, records = bench_env.comparison_rows(factors)
    assert records[0]["now_vs_baseline"] == pytest.approx(2.5)
    assert records[0]["now_vs_minitaur"] == pytest.approx(12.5)
    assert records[0]["met"] and "met" in lines[-1]


def test_detached_worktrees_are_removed_after(tmp_path) -> None:
    head = worktrees.short_revision("HEAD")
    assert worktrees.is_revision(head) and not worktrees.is_revision("no-such-revision")
    with worktrees.detached({"a": head}) as trees:
        tree = trees["a"]
        assert (tree / "pyproject.toml").is_file()
        listed = subprocess.run(["git", "worktree", "list"], cwd=REPO, capture_output=True,
                                text=True).stdout
        assert str(tree) in listed
    assert not tree.exists()
    listed = subprocess.run(["git", "worktree", "list"], cwd=REPO, capture_output=True,
                            text=True).stdout
    assert str(tree) not in listed


def test_minitaur_imports_without_gym_in_its_own_process() -> None:
    code = ("import sys; sys.path.insert(0, 'benchmarks')\n"
            "import minitaur_yardstick as m\n"
            "env = m.make_minitaur()\n"
            "import numpy as np\n"
            "obs, reward, done, info = env.step(np.zeros(8))\n"
            "print(m.sim_seconds_per_step(env), obs.shape)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-2:] == ["0.01", "(28,)"]
