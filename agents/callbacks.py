"""Training callbacks: the difficulty curriculum, evaluation on held-out seeded courses
(keeping the best policy), and the env-step throughput."""

from __future__ import annotations

import json
import shutil
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import VecNormalize

from agents.config import TrainConfig
from agents.eval_worker import EvalWorker
from agents.factory import MODEL_FILE, VECNORM_FILE, save_policy
from agents.policy import DeterministicPolicy
from agents.rollout import validation_summary
from estimator.fileio import atomic_path

EVALUATIONS_FILE = "evaluations.json"
SNAPSHOT_DIR = "eval_snapshots"  # policies waiting for their evaluation


class CurriculumCallback(BaseCallback):
    """Sets the training envs' difficulty from ``config.difficulty_at`` (applies at each
    env's next reset) at the start of every rollout. An event env with a curriculum sets
    its own; this then only logs the envs' mean difficulty."""

    def __init__(self, config: TrainConfig) -> None:
        super().__init__()
        self.config = config
        self.difficulty: float | None = None

    def _on_rollout_start(self) -> None:
        if self.config.is_event_env and self.config.curriculum:
            if self.config.ladder is not None:
                levels = self.training_env.get_attr("level")
                self.logger.record("curriculum/level", float(np.mean(levels)))
                return
            levels = self.training_env.get_attr("difficulty")
            self.logger.record("curriculum/difficulty", float(np.mean(levels)))
            return
        difficulty = round(self.config.difficulty_at(self.num_timesteps), 3)
        if difficulty != self.difficulty:
            self.training_env.env_method("set_difficulty", difficulty)
            self.difficulty = difficulty
        self.logger.record("curriculum/difficulty", difficulty)

    def _on_step(self) -> bool:
        return True


class HeldOutEvalCallback(BaseCallback):
    """Every ``config.eval_freq`` env steps, run the deterministic policy on the same
    ``config.eval_episodes`` held-out courses (``agents.rollout.validation_summary``: seeds
    ``VALIDATION_SEED_BASE + i``, at the target difficulty or a ladder run's
    ``eval_levels``); keep the best policy (success rate, then distance) in ``run_dir/best``.

    With ``config.eval_workers`` = 1 (the default) the evaluation runs in its own process
    (``agents.eval_worker``): the policy is saved to ``run_dir/eval_snapshots/STEPS`` and
    training goes on; each result is recorded when it arrives (at a later step), in order,
    and the last ones are awaited at the end of training. With 0 it runs here, inline.

    Each evaluation is appended to ``run_dir/evaluations.json`` (the learning curve) and
    logged under ``eval/``. ``resumed_at``: the checkpoint's step count when resuming; the
    curve continues from there (later points, from after the checkpoint, are dropped).
    """

    def __init__(self, config: TrainConfig, run_dir: Path, resumed_at: int | None = None) -> None:
        super().__init__()
        self.config = config
        self.run_dir = Path(run_dir)
        self.worker = EvalWorker() if config.eval_workers else None
        self.env = (None if self.worker else
                    gym.make(f"quadenv:{config.env_id}", **config.validation_env_kwargs()))
        self._pending: deque[tuple[int, Path, Future]] = deque()
        self.history: list[dict] = []
        path = self.run_dir / EVALUATIONS_FILE
        if resumed_at is not None and path.is_file():
            self.history = [h for h in json.loads(path.read_text())
                            if h["timesteps"] <= resumed_at]
        self.best = max(((h["success_rate"], h["distance_m"]) for h in self.history),
                        default=(-1.0, -np.inf))
        self._last_eval = self.history[-1]["timesteps"] if self.history else 0

    def _on_step(self) -> bool:
        while self._pending and self._pending[0][2].done():
            self._collect(*self._pending.popleft())
        if self.num_timesteps - self._last_eval >= self.config.eval_freq:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps != self._last_eval:
            self.evaluate()
        while self._pending:
            self._collect(*self._pending.popleft())
        if self.worker is not None:
            self.worker.close()
        if self.env is not None:
            self.env.close()

    def evaluate(self) -> None:
        """Start an evaluation of the policy as it is now (or run it, inline)."""
        self._last_eval = timesteps = int(self.num_timesteps)
        vecnormalize = self.model.get_vec_normalize_env()
        if self.worker is not None and isinstance(vecnormalize, VecNormalize):
            folder = self.run_dir / SNAPSHOT_DIR / str(timesteps)
            save_policy(self.model, vecnormalize, folder)
            future = self.worker.submit(self.config.env_id,
                                        self.config.validation_env_kwargs(),
                                        self.config.algo, folder,
                                        self.config.eval_episodes, self._levels)
            self._pending.append((timesteps, folder, future))
            return

        policy = DeterministicPolicy(self.model, vecnormalize.normalize_obs
                                     if isinstance(vecnormalize, VecNormalize) else None)

        env = self.env or gym.make(f"quadenv:{self.config.env_id}",
                                   **self.config.validation_env_kwargs())
        self.env = env
        summary = validation_summary(env, policy, self.config.eval_episodes, self._levels)
        self._record(timesteps, summary, vecnormalize)

    @property
    def _levels(self) -> tuple[int, ...]:
        return self.config.eval_levels if self.config.ladder is not None else ()

    def _collect(self, timesteps: int, folder: Path, future: Future) -> None:
        self._record(timesteps, future.result(), folder)
        shutil.rmtree(folder, ignore_errors=True)

    def _record(self, timesteps: int, summary: dict, policy: Path | VecNormalize | None) -> None:
        """Append an evaluation; keep its policy (a snapshot folder, or the live model with
        these statistics) as the best if it scored best."""
        summary = {"timesteps": timesteps, **summary}
        self.history.append(summary)
        for key in ("success_rate", "fall_rate", "distance_m", "return", "peak_impact_n"):
            if summary[key] is not None:
                self.logger.record(f"eval/{key}", summary[key])
        score = (summary["success_rate"], summary["distance_m"])
        if score > self.best and policy is not None:
            self.best = score
            best = self.run_dir / "best"
            if isinstance(policy, Path):
                best.mkdir(parents=True, exist_ok=True)
                for name in (MODEL_FILE, VECNORM_FILE):
                    with atomic_path(best / name) as tmp:
                        shutil.copyfile(policy / name, tmp)
            else:
                save_policy(self.model, policy, best)
            with atomic_path(best / "eval.json") as tmp:
                tmp.write_text(json.dumps(summary, indent=2))
        with atomic_path(self.run_dir / EVALUATIONS_FILE) as tmp:
            tmp.write_text(json.dumps(self.history, indent=2))


class ThroughputCallback(BaseCallback):
    """Env steps per second while collecting rollouts (policy inference included, gradient
    updates and evaluations excluded), logged as ``time/collect_steps_per_s``."""

    def __init__(self) -> None:
        super().__init__()
        self.collect_seconds = 0.0
        self.collected = 0
        self._start = 0.0
        self._start_steps = 0

    def _on_rollout_start(self) -> None:
        self._start, self._start_steps = time.perf_counter(), self.num_timesteps

    def _on_rollout_end(self) -> None:
        self.collect_seconds += time.perf_counter() - self._start
        self.collected += self.num_timesteps - self._start_steps
        if self.collect_seconds > 0:
            self.logger.record("time/collect_steps_per_s", self.collected / self.collect_seconds)

    def _on_step(self) -> bool:
        return True

    @property
    def steps_per_second(self) -> float | None:
        return self.collected / self.collect_seconds if self.collect_seconds > 0 else None


class KeepNewestBufferCheckpoint(CheckpointCallback):
    """SB3's checkpoints (model, VecNormalize and, for an off-policy algorithm, its replay
    buffer, which a resumed run needs to go on learning as it was), keeping only the newest
    replay buffer: each holds the whole buffer (~100 MB at 200 000 transitions).
    ``after_save``: called after each checkpoint is saved (the study archives it)."""

    def __init__(self, *args, after_save: Callable[[], object] | None = None,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.after_save = after_save

    def _on_step(self) -> bool:
        result = super()._on_step()
        if self.n_calls % self.save_freq == 0:
            if self.save_replay_buffer:
                newest = Path(self._checkpoint_path("replay_buffer_", extension="pkl"))
                for buffer in Path(self.save_path).glob(
                        f"{self.name_prefix}_replay_buffer_*"):
                    if buffer != newest:
                        buffer.unlink()
            if self.after_save is not None:
                self.after_save()
        return result
