"""A light progress bar for training (SB3's rich bar costs ~30 % of the env throughput
here: it redraws on every step)."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm


class ProgressBarCallback(BaseCallback):
    """tqdm bar over the run's env steps; redraws at most twice a second.

    PPO collects whole rollouts, so a run ends up to one rollout past ``total``; the bar stops
    at ``total`` (tqdm drops the total from its display once it is passed).
    """

    def __init__(self, total: int, initial: int = 0) -> None:
        super().__init__()
        self.total, self.initial = total, initial
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, initial=self.initial, unit="step", mininterval=0.5,
                        smoothing=0.05, dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(min(self.training_env.num_envs, self.total - self.bar.n))
        return True

    def _on_training_end(self) -> None:
        self.bar.close()
