"""A saved policy as a plain ``obs -> action`` callable for one (unvectorised) env.

Checks that the env's observation layout is the one the policy was trained on, and applies
the run's saved VecNormalize statistics to each observation.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from agents.config import load_run_config
from agents.factory import (
    ALGORITHMS,
    MODEL_FILE,
    VECNORM_FILE,
    check_layout,
    checkpoint_files,
)


def pretrained_dir() -> Path:
    """The policy that ships with the package (``agents/pretrained``)."""
    return Path(str(resources.files("agents") / "pretrained"))


def policy_files(run_dir: Path, which: str | int = "best") -> tuple[Path, Path]:
    """(model, VecNormalize statistics) of a run's policy: ``which`` is "best" (the best
    on held-out courses, ``run_dir/best``; the final one if the run kept none), "final"
    or a checkpoint's timesteps (an int)."""
    run_dir = Path(run_dir)
    if isinstance(which, int) and not isinstance(which, bool):
        return checkpoint_files(run_dir, which)
    if which not in ("best", "final"):
        raise ValueError(f"which must be 'best', 'final' or a checkpoint's timesteps (int), "
                         f"got {which!r}")
    folder = run_dir / "best"
    if which == "final" or not (folder / MODEL_FILE).is_file():
        folder = run_dir
    return folder / MODEL_FILE, folder / VECNORM_FILE


class SavedPolicy:
    """A trained policy from a run folder (or the shipped one), for one env at a time.

    Args:
        run_dir: the run folder (``config.json`` + saved models).
        which: "best", "final" or a checkpoint's timesteps (``policy_files``).
        mask_impact: replace the impact channel with zeros ("no contact") before the
            policy sees it: an ablation of what the policy does with the channel.
    """

    def __init__(self, run_dir: Path, which: str | int = "best", mask_impact: bool = False
                 ) -> None:
        self.run_dir = Path(run_dir)
        self.config, self.record = load_run_config(self.run_dir)
        model, self._stats_path = policy_files(self.run_dir, which)
        for path in (model, self._stats_path):
            if not path.is_file():
                raise FileNotFoundError(f"{path} is missing: the run has no such saved "
                                        "policy (yet)")
        self.model = ALGORITHMS[self.config.algo].load(model, device="cpu")
        self.mask_impact = mask_impact

    def make_env(self, env_id: str | None = None, **overrides) -> gym.Env:
        """An evaluation env like the training one (its observation arm, at the target
        difficulty, no curriculum), on ``env_id``."""
        kwargs = {**self.config.env_make_kwargs(evaluation=True), **overrides}
        return gym.make(f"quadenv:{env_id or self.config.env_id}", **kwargs)

    def bind(self, env: gym.Env, other_arm: bool = False) -> Callable[[np.ndarray], np.ndarray]:
        """The deterministic policy for ``env``; raises ``LayoutMismatchError`` if ``env``'s
        observation layout is not the training one. ``other_arm``: an ablation, the
        policy on another arm whose observation has the same blocks (e.g. a policy of the
        event env's "estimated" arm fed the "true" channel)."""
        layout = env.unwrapped.layout
        saved = self.record["observation_layout"]
        if other_arm:
            saved = {**saved, "impact_obs": layout.channel}  # the signature's key
        check_layout(saved, layout, f"the policy in {self.run_dir}")
        # VecNormalize.load needs a vec env; a single-env wrapper of the same spaces will do.
        stats = VecNormalize.load(str(self._stats_path), DummyVecEnv([spaces_only(env)]))
        stats.training, stats.norm_reward = False, False
        masked = [layout[name] for name in ("impact_force", "impact_flag", "impact_force_std")
                  if name in layout] if self.mask_impact else []
        if self.mask_impact and not masked:
            raise ValueError(f"mask_impact needs QuadImpact-v0's impact blocks; the "
                             f"{layout.channel!r} arm has none (on the event env, ablate "
                             "the channel with the env's shuffle_channel=True instead)")

        def observe(obs: np.ndarray) -> np.ndarray:
            if masked:
                obs = obs.copy()
                for part in masked:
                    obs[part] = 0.0
            return stats.normalize_obs(obs)

        return DeterministicPolicy(self.model, observe)


class DeterministicPolicy:
    """A model's deterministic action for one env's observation, ``obs -> action``.

    A recurrent model (sb3-contrib's RecurrentPPO) keeps its LSTM state from step to step;
    ``agents.rollout.run_episode`` calls ``reset`` at each episode's start.

    Args:
        model: a trained SB3 / sb3-contrib model.
        observe: applied to each observation first (e.g. VecNormalize's ``normalize_obs``).
    """

    def __init__(self, model, observe: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> None:
        self.model = model
        self.observe = observe
        self.recurrent = hasattr(model.policy, "lstm_actor")
        self.reset()

    def reset(self) -> None:
        """Forget the recurrent state: the next observation starts an episode."""
        self._state = None
        self._episode_start = np.ones((1,), dtype=bool)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.observe is not None:
            obs = self.observe(obs)
        if not self.recurrent:
            return self.model.predict(obs, deterministic=True)[0]
        action, self._state = self.model.predict(
            obs, state=self._state, episode_start=self._episode_start, deterministic=True)
        self._episode_start = np.zeros((1,), dtype=bool)
        return action


def spaces_only(env: gym.Env) -> Callable[[], gym.Env]:
    """An env factory for ``VecNormalize.load``, which checks the spaces of a vec env:
    a placeholder with ``env``'s spaces that cannot step."""
    return lambda: _Spaces(env)


class _Spaces(gym.Env):
    """Carries an env's spaces (VecNormalize.load checks them) without touching the env."""

    def __init__(self, env: gym.Env) -> None:
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("a spaces-only placeholder")

    def step(self, action):
        raise RuntimeError("a spaces-only placeholder")
