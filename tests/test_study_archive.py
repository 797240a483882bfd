"""The study's archive in git: what it keeps of a run, restoring it, and runs recovered
from a report. (The study end to end with an archive: ``test_study``.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.config import save_run_config
from agents.factory import checkpoint_files
from studies.arms.archive import (
    MODEL_FILE,
    VECNORM_FILE,
    archive_run,
    read_timings,
    recover,
    restore,
    run_segments,
    run_steps,
)
from studies.arms.design import run_name, study_configs
from studies.arms.report import _test_seconds

CONFIG = study_configs(seeds=1, timesteps=256, arms=["estimated"], eval_freq=128,
                       checkpoint_freq=128)[0]
LAYOUT = {"impact_obs": "estimated", "size": 3, "blocks": [["q", 3]]}


def unfinished_run(runs: Path, checkpoints: tuple[int, ...] = (128, 256)) -> Path:
    """A run folder as training leaves it, with placeholder policy files."""
    run = runs / run_name(CONFIG)
    save_run_config(run, CONFIG, LAYOUT)
    (run / "evaluations.json").write_text(json.dumps([{"timesteps": 128}]))
    for steps in checkpoints:
        for path in checkpoint_files(run, steps):
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(f"policy at {steps}".encode())
    (run / "best").mkdir()
    (run / "best" / MODEL_FILE).write_bytes(b"best")
    (run / "tb").mkdir()
    return run


def finish(run: Path, steps: int = 384) -> None:
    (run / "summary.json").write_text(json.dumps({"timesteps": steps}))
    (run / MODEL_FILE).write_bytes(b"final")
    (run / VECNORM_FILE).write_bytes(b"final stats")
    (run / "test").mkdir()
    (run / "test" / "policy__mixed.json").write_text(json.dumps({"seconds": 7.0, "rows": []}))


def files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


def test_the_archive_keeps_the_newest_checkpoint_then_the_final_policy(tmp_path) -> None:
    run = unfinished_run(tmp_path / "runs")
    entry = archive_run(run, tmp_path / "archive")
    newest = {str(p.relative_to(run)) for p in checkpoint_files(run, 256)}
    assert files(entry) == {"config.json", "evaluations.json", "timings.json", *newest}
    assert run_steps(entry) == 256
    finish(run)
    entry = archive_run(run, tmp_path / "archive")
    assert files(entry) == {"config.json", "evaluations.json", "timings.json", "summary.json",
                            MODEL_FILE, VECNORM_FILE, "test/policy__mixed.json"}
    assert (entry / MODEL_FILE).read_bytes() == b"final"
    assert run_steps(entry) == 384
    assert not list(tmp_path.glob("archive/.*"))  # no staging folder left behind


def test_a_run_without_a_checkpoint_is_not_archived(tmp_path) -> None:
    run = unfinished_run(tmp_path / "runs", checkpoints=())
    assert archive_run(run, tmp_path / "archive") is None
    assert not (tmp_path / "archive").exists()


def test_a_failed_archive_leaves_the_old_entry_and_no_staging(tmp_path) -> None:
    run = unfinished_run(tmp_path / "runs")
    archive_run(run, tmp_path / "archive")
    before = files(tmp_path / "archive" / run.name)
    finish(run)
    (run / "test" / "steps.json").mkdir()  # a folder where a score file is expected
    with pytest.raises(OSError):
        archive_run(run, tmp_path / "archive")
    assert files(tmp_path / "archive" / run.name) == before
    assert [p.name for p in (tmp_path / "archive").iterdir()] == [run.name]


def test_an_archived_run_further_on_is_not_replaced_by_a_run_behind_it(tmp_path) -> None:
    ahead = unfinished_run(tmp_path / "ahead")
    finish(ahead)
    archive_run(ahead, tmp_path / "archive")
    behind = unfinished_run(tmp_path / "behind", checkpoints=(128,))
    archive_run(behind, tmp_path / "archive")
    assert run_steps(tmp_path / "archive" / behind.name) == 384


def test_restore_fills_in_missing_runs_and_leaves_present_ones(tmp_path, capsys) -> None:
    run = unfinished_run(tmp_path / "runs")
    archive_run(run, tmp_path / "archive")
    fresh = tmp_path / "fresh"
    assert restore(fresh, tmp_path / "archive") == [run.name]
    assert files(fresh / run.name) == files(tmp_path / "archive" / run.name)
    assert run_steps(fresh / run.name) == 256  # the study resumes it from there
    assert restore(fresh, tmp_path / "archive") == []
    # A local folder behind its archived copy is left alone, and the message says so.
    for path in (fresh / run.name / "checkpoints").glob("*256_steps*"):
        path.unlink()
    assert restore(fresh, tmp_path / "archive") == []
    assert "is behind its archived copy (0 against 256 steps)" in capsys.readouterr().err
    assert restore(tmp_path / "other", tmp_path / "no-archive") == []


def test_timings_of_folders_no_longer_here_are_counted_once(tmp_path) -> None:
    from torch.utils.tensorboard import SummaryWriter

    run = unfinished_run(tmp_path / "runs")
    finish(run)
    earlier = {"first_step": 2048, "last_step": 128, "seconds": 60.0, "steps_per_s": 2.0}
    (run / "timings.json").write_text(json.dumps({"train_segments": [earlier],
                                                  "test_seconds": 5.0}))
    writer = SummaryWriter(str(run / "tb" / "run_2"))  # the resumed process's logs
    for step, wall_time in ((2048, 100.0), (4096, 110.0)):
        writer.add_scalar("time/fps", 100.0, step, walltime=wall_time)
    writer.close()
    here = {"first_step": 2048, "last_step": 4096, "seconds": 10.0, "steps_per_s": 204.8}
    assert run_segments(run) == [earlier, here]
    assert _test_seconds(run) == 12.0
    entry = archive_run(run, tmp_path / "archive")
    assert read_timings(entry) == {"train_segments": [earlier, here], "test_seconds": 5.0}
    # The restored folder has no tb/: its timings are the archived ones, nothing twice.
    restore(tmp_path / "fresh", tmp_path / "archive")
    assert run_segments(tmp_path / "fresh" / run.name) == [earlier, here]
    assert _test_seconds(tmp_path / "fresh" / run.name) == 12.0


def test_recovered_runs_carry_the_reports_records_and_no_policy(tmp_path) -> None:
    from studies.arms.archive import has_policy
    from studies.arms.design import cached_score, score_path

    rows = [{"seed": 1_010_000 + i, "success": 1.0, "fall": 0.0, "distance": 1.4,
             "fall_reason": None} for i in range(2)]
    report = {"design": {"env_kwargs": {"course_length": 1.5}},
              "runs": [{"name": run_name(CONFIG), "config": CONFIG.__dict__ | {},
                        "train": {"timesteps": 256}, "curve": [{"timesteps": 256}],
                        "test_seconds": 30.0,
                        "train_segments": [{"first_step": 2048, "last_step": 256,
                                            "seconds": 9.0, "steps_per_s": 3.0}],
                        "test": {"policy": {"mixed": rows},
                                 "shuffled features": {"mixed": rows}}}],
              "baselines": [{"name": "nominal gait", "terrain": "mixed",
                             "candidate": [0.0, 0.0, 0.0], "episodes": 2, "rows": rows}]}
    path = tmp_path / "results.json"
    path.write_text(json.dumps(report))
    archive = tmp_path / "archive"
    assert recover(path, {"estimated": LAYOUT}, archive) == [
        "baselines/nominal_gait__mixed.json", run_name(CONFIG)]
    entry = archive / run_name(CONFIG)
    assert run_steps(entry) == 256 and not has_policy(entry)
    for variant in ("policy", "shuffled features"):  # fresh under the study's own check
        assert cached_score(score_path(entry, variant, "mixed"), 2, 256, variant)["rows"] == rows
    assert json.loads((entry / "config.json").read_text())["observation_layout"] == LAYOUT
    assert _test_seconds(entry) == 30.0
    assert run_segments(entry) == report["runs"][0]["train_segments"]
    baseline = json.loads((archive / "baselines" / "nominal_gait__mixed.json").read_text())
    assert baseline["course_length"] == 1.5 and baseline["rows"] == rows
    assert recover(path, {"estimated": LAYOUT}, archive) == []  # nothing twice
    # Restored and archived again (the study archives every run it scores): the same.
    restore(tmp_path / "runs", archive)
    again = archive_run(tmp_path / "runs" / run_name(CONFIG), tmp_path / "again")
    assert files(again) == files(entry)
    assert read_timings(again) == read_timings(entry)
    with pytest.raises(KeyError):  # an arm without its layout
        recover(path, {}, tmp_path / "other")


def test_the_study_archives_each_checkpoint_as_training_saves_it(tmp_path,
                                                                 monkeypatch) -> None:
    """A session cut short mid-run leaves the run's newest checkpoint in the archive."""
    import studies.arms.run as study

    config = study_configs(seeds=1, timesteps=256, arms=["blind"], eval_freq=256,
                           eval_episodes=1, checkpoint_freq=128,
                           hyperparams={"n_steps": 128, "batch_size": 64, "n_epochs": 1},
                           env_kwargs={"course_length": 1.5}, eval_workers=0)[0]
    run, archive = tmp_path / "runs" / run_name(config), tmp_path / "archive"
    seen = []

    def archive_and_look(folder: Path, into: Path) -> Path:
        entry = archive_run(folder, into)
        seen.append((run_steps(entry), (entry / "summary.json").exists()))
        return entry

    monkeypatch.setattr(study, "archive_run", archive_and_look)
    study.train_or_resume(config, run, archive)
    assert seen == [(128, False), (256, False)]  # each checkpoint, before the run finished
    assert files(archive / run.name) >= {f"checkpoints/{p.name}"
                                         for p in checkpoint_files(run, 256)}


def test_archive_now_keeps_the_runs_progress_and_the_baselines_scores(tmp_path) -> None:
    from studies.arms.run import main

    runs, out = tmp_path / "runs", tmp_path / "out"
    run = unfinished_run(runs)
    (runs / "baselines").mkdir()
    (runs / "baselines" / "nominal_gait__mixed-6.json").write_text('{"rows": []}')
    main(["--seeds", "1", "--arms", "estimated", "--timesteps", "256", "--eval-freq", "128",
          "--checkpoint-freq", "128", "--runs", str(runs), "--out", str(out), "--archive-now"])
    archive = out / "runs"
    assert files(archive / run.name) >= {"config.json", "evaluations.json"}
    assert run_steps(archive / run.name) == 256
    assert (archive / "baselines" / "nominal_gait__mixed-6.json").read_text() == '{"rows": []}'
