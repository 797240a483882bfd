"""Train a policy on a QuadImpact env: the function behind ``train_rl.py`` and the study.

Run folder layout::

    RUN/config.json            the full TrainConfig, observation layout, package versions
    RUN/model.zip, RUN/vecnormalize.pkl           the final policy and its obs statistics
    RUN/best/                  the best policy on the held-out courses (+ eval.json)
    RUN/checkpoints/           periodic checkpoints (model + VecNormalize, and the newest
                               replay buffer of an off-policy run), for --resume
    RUN/evaluations.json       the learning curve on the held-out courses
    RUN/tb/                    TensorBoard logs
    RUN/summary.json           wall time, throughput, final evaluation
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from collections.abc import Callable
from pathlib import Path

import torch
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecNormalize

from agents.callbacks import (
    CurriculumCallback,
    HeldOutEvalCallback,
    KeepNewestBufferCheckpoint,
    ThroughputCallback,
)
from agents.config import TrainConfig, load_run_config, save_run_config
from agents.factory import (
    ALGORITHMS,
    CHECKPOINT_DIR,
    CHECKPOINT_PREFIX,
    POLICIES,
    check_layout,
    checkpoint_files,
    make_training_env,
    normalize,
    replay_buffer_file,
    save_policy,
)
from agents.progress import ProgressBarCallback
from estimator.fileio import atomic_path


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path, int] | None:
    """(model, vecnormalize, timesteps) of the newest checkpoint in ``run_dir``, or None."""
    found = []
    for model in (Path(run_dir) / CHECKPOINT_DIR).glob(f"{CHECKPOINT_PREFIX}_*_steps.zip"):
        steps = int(re.search(r"_(\d+)_steps\.zip$", model.name).group(1))
        stats = checkpoint_files(run_dir, steps)[1]
        if stats.is_file():
            found.append((model, stats, steps))
    return max(found, key=lambda item: item[2], default=None)


def train(config: TrainConfig, run_dir: Path, resume: bool = False, progress_bar: bool = False,
          argv: list[str] | None = None, verbose: int = 0,
          on_checkpoint: Callable[[], object] | None = None) -> dict:
    """Train (or, with ``resume``, continue from the newest checkpoint in ``run_dir``);
    ``on_checkpoint`` is called after each checkpoint is saved.

    Returns the run summary (also written to ``run_dir/summary.json``).
    """
    run_dir = Path(run_dir)
    if resume:
        saved, record = load_run_config(run_dir)
        if dataclasses.replace(saved, timesteps=config.timesteps) != config:
            raise ValueError(f"--resume continues {run_dir} with its saved config; only "
                             "--timesteps may change")
    elif (run_dir / "config.json").exists():
        raise FileExistsError(f"{run_dir} already holds a run; pass --resume to continue it "
                              "or choose another --out")
    set_random_seed(config.seed)
    torch.set_num_threads(1)  # the envs need the cores; a 128x128 MLP gains nothing from more
    curriculum = CurriculumCallback(config)
    algo = ALGORITHMS[config.algo]
    checkpoint = latest_checkpoint(run_dir) if resume else None
    if resume and checkpoint is None:
        raise FileNotFoundError(f"no checkpoint in {run_dir / CHECKPOINT_DIR} to resume from")
    done = checkpoint[2] if checkpoint else 0
    off_policy = issubclass(algo, OffPolicyAlgorithm)
    buffer = replay_buffer_file(run_dir, done) if checkpoint and off_policy else None
    if buffer is not None and not buffer.is_file():
        raise FileNotFoundError(
            f"{buffer} is missing: an off-policy run resumes with the replay buffer saved "
            "beside its newest checkpoint (without it, it would go on learning from an empty "
            "buffer). Start the run again in a new folder")
    # A resumed run draws new courses: its envs are seeded past the steps already taken.
    venv = make_training_env(config, difficulty=config.difficulty_at(done), seed_offset=done)
    layout = venv.get_attr("layout", [0])[0]
    if resume:
        check_layout(record["observation_layout"], layout, f"the run in {run_dir}")
    save_run_config(run_dir, config, layout.signature(), argv)
    if checkpoint is not None:
        model_path, stats_path, _ = checkpoint
        vecnormalize = VecNormalize.load(str(stats_path), venv)
        model = algo.load(model_path, env=vecnormalize, device="cpu")
        model.tensorboard_log = str(run_dir / "tb")  # not the saved path: runs can move
        if buffer is not None:
            model.load_replay_buffer(buffer)
    else:
        vecnormalize = normalize(venv, config)
        model = algo(POLICIES.get(config.algo, "MlpPolicy"), vecnormalize, seed=config.seed,
                     device="cpu", verbose=verbose, tensorboard_log=str(run_dir / "tb"),
                     **config.algo_kwargs())
    throughput = ThroughputCallback()
    evaluation = HeldOutEvalCallback(config, run_dir, resumed_at=done if resume else None)
    progress = [ProgressBarCallback(config.timesteps, model.num_timesteps)] if progress_bar else []
    callbacks = CallbackList([
        *progress, curriculum, throughput, evaluation,
        KeepNewestBufferCheckpoint(max(config.checkpoint_freq // config.n_envs, 1),
                                   str(run_dir / CHECKPOINT_DIR), name_prefix=CHECKPOINT_PREFIX,
                                   save_vecnormalize=True,
                                   save_replay_buffer=off_policy, after_save=on_checkpoint),
    ])
    start = time.perf_counter()
    remaining = config.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=callbacks, reset_num_timesteps=not resume,
                    tb_log_name="run")
    wall = time.perf_counter() - start
    save_policy(model, vecnormalize, run_dir)
    venv.close()
    summary = {
        "timesteps": int(model.num_timesteps),
        "wall_seconds": wall,
        "collect_steps_per_s": throughput.steps_per_second,
        "overall_steps_per_s": remaining / wall if remaining > 0 and wall > 0 else None,
        "final_eval": evaluation.history[-1] if evaluation.history else None,
        "best_eval": max(evaluation.history,
                         key=lambda h: (h["success_rate"], h["distance_m"]), default=None),
    }
    with atomic_path(run_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    return summary

