"""Vectorised, normalised training and evaluation envs, and loading a saved policy into an
env whose observation layout must match the one it was trained on."""

from __future__ import annotations

from pathlib import Path

from sb3_contrib import TQC, RecurrentPPO
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

from agents.config import MODEL_FILE, VECNORM_FILE, TrainConfig
from agents.info_filter import TrainingInfoFilter
from quadenv.observation import ObservationLayout

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC,
                                               "recurrent_ppo": RecurrentPPO, "tqc": TQC}
POLICIES = {"recurrent_ppo": "MlpLstmPolicy"}  # the others: "MlpPolicy"
# Checkpoints: SB3 CheckpointCallback file names with this prefix, in RUN/checkpoints.
CHECKPOINT_DIR, CHECKPOINT_PREFIX = "checkpoints", "ckpt"


def checkpoint_files(run_dir: Path, timesteps: int) -> tuple[Path, Path]:
    """(model, VecNormalize statistics) of ``run_dir``'s checkpoint at ``timesteps``."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    return (folder / f"{CHECKPOINT_PREFIX}_{timesteps}_steps.zip",
            folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{timesteps}_steps.pkl")


def replay_buffer_file(run_dir: Path, timesteps: int) -> Path:
    """The replay buffer an off-policy run saved with its checkpoint at ``timesteps``."""
    return (Path(run_dir) / CHECKPOINT_DIR
            / f"{CHECKPOINT_PREFIX}_replay_buffer_{timesteps}_steps.pkl")


class LayoutMismatchError(ValueError):
    """A policy was loaded into an env whose observation layout differs from its own."""


def make_training_env(config: TrainConfig, difficulty: float | None = None,
                      seed_offset: int = 0) -> VecEnv:
    """``config.n_envs`` monitored envs (``SubprocVecEnv`` when more than one, unless
    ``config.vec_env`` is "dummy"); env i is seeded with ``config.seed + seed_offset + i``.
    Each env's ``info`` is cut to what training reads (``TrainingInfoFilter``) before it
    crosses the process pipe."""
    subproc = config.n_envs > 1 and config.vec_env == "subproc"
    return make_vec_env(
        f"quadenv:{config.env_id}", n_envs=config.n_envs, seed=config.seed + seed_offset,
        vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv,
        env_kwargs=config.env_make_kwargs(difficulty),
        monitor_kwargs={"info_keywords": ("is_success",)},
        wrapper_class=TrainingInfoFilter)


def normalize(venv: VecEnv, config: TrainConfig) -> VecNormalize:
    return VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0,
                        gamma=config.algo_kwargs().get("gamma", 0.99))


def check_layout(saved_signature: dict, layout: ObservationLayout, source: str) -> None:
    """Raise ``LayoutMismatchError`` unless ``layout`` (an env's) is the saved one."""
    current = layout.signature()
    if current != saved_signature:
        raise LayoutMismatchError(
            f"{source} was trained on the {saved_signature.get('impact_obs')!r} arm "
            f"({saved_signature.get('size')} observations: "
            f"{[b[0] for b in saved_signature.get('blocks', [])]}), but this env is the "
            f"{current['impact_obs']!r} arm ({current['size']}: "
            f"{[b[0] for b in current['blocks']]}); make the env with the policy's arm "
            f"(channel) "
            f"{saved_signature.get('impact_obs')!r} to evaluate it")


def save_policy(model: BaseAlgorithm, vecnormalize: VecNormalize, folder: Path) -> None:
    """The model and its observation-normalisation statistics, side by side."""
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / MODEL_FILE)
    vecnormalize.save(str(folder / VECNORM_FILE))
