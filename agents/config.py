"""A training run's full configuration, written to its run folder so it can be reproduced,
resumed and evaluated with the env it was trained on."""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
from dataclasses import dataclass, field
from importlib import metadata, resources
from pathlib import Path
from typing import Any, Literal

from estimator.fileio import atomic_path, read_results
from estimator.registry import PAPER_ESTIMATOR, default_estimator, estimator_names
from quadenv.ladder import REFERENCE_LEVEL, check_kind, check_level
from quadenv.observation import CHANNELS, IMPACT_OBS
from quadenv.rates import CONTROL_RATE_HZ, LEGACY_CONTROL_HZ

CONFIG_FILE = "config.json"
# A saved policy: the model and its observation statistics, side by side.
MODEL_FILE, VECNORM_FILE = "model.zip", "vecnormalize.pkl"
# quadimpact-blind-baseline's best constant action per terrain (clearance, step length,
# touchdown offset on every leg, chosen on validation courses), package data written by
# ``quadimpact-blind-baseline --ship``: on mixed, what the main job's zero action means (the
# env's ``base_action``). Read it with ``best_blind_action``.
BEST_BLIND_FILE = "best_blind.json"
ALGOS = ("ppo", "sac", "recurrent_ppo", "tqc")
# A ladder run's model selection: its validation courses cycle through these levels, today's
# difficulty 1 (REFERENCE_LEVEL) and the four above it, where a blind gait stops crossing
# (docs/studies/ladder.md); the mean success over them rewards climbing, not one level.
DEFAULT_EVAL_LEVELS = tuple(range(REFERENCE_LEVEL, REFERENCE_LEVEL + 5))
DEFAULT_START_LEVEL = REFERENCE_LEVEL - 2

TRACKED_PACKAGES = ("quadimpact", "stable-baselines3", "torch", "gymnasium", "pybullet",
                    "numpy", "numba", "filterpy")

# PPO: 3e-4 with 10 epochs clipped 35-45 % of the samples here (approx. KL 0.03-0.05), so
# the steps are smaller and fewer.
PPO_DEFAULTS: dict[str, Any] = {
    "learning_rate": 1e-4, "n_steps": 2048, "batch_size": 256, "n_epochs": 5,
    "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
    "policy_kwargs": {"net_arch": {"pi": [128, 128], "vf": [128, 128]},
                      "log_std_init": -1.0},
}
SAC_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3e-4, "buffer_size": 200_000, "batch_size": 256, "learning_starts": 2000,
    "train_freq": 1, "gradient_steps": 1, "gamma": 0.99, "tau": 0.005,
    "policy_kwargs": {"net_arch": [128, 128]},
}
# sb3-contrib's. RecurrentPPO: PPO's settings with an LSTM (memory of the contact history
# beyond the observation's 3 steps); the LSTM replaces the first hidden layer.
RECURRENT_PPO_DEFAULTS: dict[str, Any] = {
    **{k: v for k, v in PPO_DEFAULTS.items() if k != "policy_kwargs"},
    "policy_kwargs": {"net_arch": {"pi": [128], "vf": [128]}, "lstm_hidden_size": 128,
                      "log_std_init": -1.0},
}
# TQC: SAC's settings with distributional critics (25 quantiles, 2 dropped per net).
TQC_DEFAULTS: dict[str, Any] = {
    **{k: v for k, v in SAC_DEFAULTS.items() if k != "policy_kwargs"},
    "top_quantiles_to_drop_per_net": 2,
    "policy_kwargs": {"net_arch": [128, 128], "n_quantiles": 25},
}
ALGO_DEFAULTS = {"ppo": PPO_DEFAULTS, "sac": SAC_DEFAULTS,
                 "recurrent_ppo": RECURRENT_PPO_DEFAULTS, "tqc": TQC_DEFAULTS}


@dataclass(frozen=True)
class TrainConfig:
    """Everything a run depends on.

    Attributes:
        algo: "ppo" (the default), "sac", or sb3-contrib's "recurrent_ppo" (an LSTM
            policy) or "tqc".
        env_id: a registered ID, QuadImpact-v0's family (``quadenv.ENV_IDS``) or the event
            env's (``quadenv.EVENT_ENV_IDS``, e.g. "QuadImpactEvents-v0").
        channel: what the policy observes, the env's ``channel``: on QuadImpact-v0's
            family its impact channel (one of ``IMPACT_OBS``: "estimated",
            "estimated_with_std", "true", "none"), on the event env's its arm (one of
            ``CHANNELS``: "blind", "currents", "estimated", "true").
        difficulty: terrain difficulty in [0, 1]; the target with a curriculum, and the
            difficulty of every evaluation (a ladder run's validation courses are at
            ``eval_levels`` instead).
        curriculum: on v0, ramp the difficulty from ``curriculum_start`` to ``difficulty``
            over the first ``curriculum_fraction`` of the timesteps; on an event env, the
            env's own adaptive curriculum (per env, on each episode's progress; legged_gym's
            levels) from ``curriculum_start``. Evaluations run at ``difficulty`` either way.
        timesteps: total env steps (all workers together).
        n_envs: envs per run.
        vec_env: how they run: "subproc", one process each (``SubprocVecEnv``, the default
            when n_envs > 1), or "dummy", one after the other in the training process
            (``DummyVecEnv``: no pipes, and the policy's forward pass shared by n_envs
            steps; see ``benchmarks/bench_training.py``).
        seed: seeds the envs (worker i gets seed + i), the policy and torch.
        eval_freq: env steps between evaluations on held-out courses.
        eval_episodes: held-out courses per evaluation.
        eval_workers: 1 runs the evaluations in their own process while training goes
            on (``agents.eval_worker``); 0 runs them inline in the training process.
        checkpoint_freq: env steps between checkpoints.
        hyperparams: algorithm keyword arguments (defaults: ``ALGO_DEFAULTS[algo]``).
        env_kwargs: extra keyword arguments for the env.
        control_hz: control (= physics) rate, Hz.
        estimator: the contact estimator behind the estimated channel, a registered name
            (``estimator.registry``; the env's ``estimator``); None: the default at
            ``control_hz`` (``estimator.registry.default_estimator``), recorded by name.
        ladder: an event env only: train on the terrain ladder of this kind
            (``quadenv.ladder.LADDER_KINDS``) from level ``start_level``, with the env's
            adaptive level curriculum when ``curriculum``; None: the env ID's course at
            ``difficulty``.
        start_level: the ladder level every training env starts at.
        eval_levels: a ladder run's validation courses: course i is at level
            ``eval_levels[i % len(eval_levels)]``; empty: ``DEFAULT_EVAL_LEVELS``.
    """

    algo: Literal["ppo", "sac", "recurrent_ppo", "tqc"] = "ppo"
    env_id: str = "QuadImpact-v0"
    channel: str = "estimated"
    difficulty: float = 1.0
    curriculum: bool = False
    curriculum_start: float = 0.3
    curriculum_fraction: float = 0.5
    timesteps: int = 400_000
    n_envs: int = 2
    vec_env: Literal["subproc", "dummy"] = "subproc"
    seed: int = 0
    eval_freq: int = 40_000
    eval_episodes: int = 10
    eval_workers: int = 1
    checkpoint_freq: int = 100_000
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    control_hz: float = CONTROL_RATE_HZ
    estimator: str | None = None
    ladder: str | None = None
    start_level: int = DEFAULT_START_LEVEL
    eval_levels: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        import quadenv

        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.env_id not in {**quadenv.ENV_IDS, **quadenv.EVENT_ENV_IDS}:
            raise ValueError(f"env_id must be one of {list(quadenv.ENV_IDS)} or "
                             f"{list(quadenv.EVENT_ENV_IDS)}, got {self.env_id!r}")
        channels = CHANNELS if self.is_event_env else IMPACT_OBS
        if self.channel not in channels:
            raise ValueError(f"channel must be one of {channels} on {self.env_id}, got "
                             f"{self.channel!r}")
        if self.is_event_env and "curriculum" in self.env_kwargs:
            raise ValueError("set the event env's curriculum with TrainConfig.curriculum, not "
                             "env_kwargs (evaluations must run without it)")
        if self.estimator is None:  # the default, by name: a later default is not this run's
            object.__setattr__(self, "estimator", default_estimator(self.control_hz))
        if "estimator" in self.env_kwargs:
            raise ValueError("set the estimator with TrainConfig.estimator, not env_kwargs")
        if not isinstance(self.estimator, str) or self.estimator not in estimator_names():
            raise ValueError(f"estimator must be a registered estimator's name (a run's "
                             f"config is JSON), one of {estimator_names()}; got "
                             f"{self.estimator!r}")
        if self.vec_env not in ("subproc", "dummy"):
            raise ValueError(f"vec_env must be 'subproc' or 'dummy', got {self.vec_env!r}")
        if self.eval_workers not in (0, 1):
            raise ValueError(f"eval_workers must be 0 (inline) or 1 (own process), got "
                             f"{self.eval_workers}")
        if not (0 <= self.curriculum_start <= 1 and 0 <= self.difficulty <= 1
                and 0 < self.curriculum_fraction <= 1):
            raise ValueError("difficulty and curriculum_start must be in [0, 1], "
                             "curriculum_fraction in (0, 1]")
        self._check_ladder()
        for name in ("timesteps", "n_envs", "eval_freq", "eval_episodes", "checkpoint_freq"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")

    def _check_ladder(self) -> None:
        # A saved config's JSON list is a tuple again, so a loaded config equals the saved one.
        object.__setattr__(self, "eval_levels", tuple(self.eval_levels))
        if {"ladder", "level"} & set(self.env_kwargs):
            raise ValueError("set a ladder run with TrainConfig.ladder, start_level and "
                             "eval_levels, not env_kwargs (evaluations set their own levels)")
        if self.ladder is None:
            if self.eval_levels:
                raise ValueError("eval_levels needs a ladder (TrainConfig.ladder)")
            return
        if not self.is_event_env:
            raise ValueError(f"a ladder run needs an event env (QuadImpactEvents-v0's family, "
                             f"whose curriculum moves the level), not {self.env_id}")
        check_kind(self.ladder)
        check_level(self.start_level)
        levels = tuple(check_level(k) for k in self.eval_levels) or DEFAULT_EVAL_LEVELS
        object.__setattr__(self, "eval_levels", levels)

    def algo_kwargs(self) -> dict[str, Any]:
        """The algorithm's keyword arguments: defaults updated by ``hyperparams``."""
        return {**json.loads(json.dumps(ALGO_DEFAULTS[self.algo])), **self.hyperparams}

    @property
    def is_event_env(self) -> bool:
        """The env is ``QuadImpactEvents-v0``'s family (it takes ``channel``)."""
        import quadenv

        return self.env_id in quadenv.EVENT_ENV_IDS

    def terrain_env_id(self, terrain: str) -> str:
        """The env ID of ``terrain`` (one of ``quadenv.ENV_IDS``' values: "mixed", "flat",
        "steps", "obstacles") in this run's env family."""
        import quadenv

        family = quadenv.EVENT_ENV_IDS if self.is_event_env else quadenv.ENV_IDS
        ids = {t: env_id for env_id, t in family.items()}
        if terrain not in ids:
            raise ValueError(f"unknown terrain {terrain!r}; one of {sorted(ids)}")
        return ids[terrain]

    @property
    def arm(self) -> str:
        """What the policy observes: ``channel`` (the name of the study's arms)."""
        return self.channel

    def env_make_kwargs(self, difficulty: float | None = None, evaluation: bool = False
                        ) -> dict[str, Any]:
        """``gym.make`` keyword arguments: a training env's (at ``difficulty``, default the
        curriculum's start; a ladder run's on its ladder from ``start_level``) or, with
        ``evaluation``, an evaluation env's (the env ID's course at the target difficulty,
        no curriculum)."""
        if evaluation:
            difficulty = self.difficulty
        elif difficulty is None:
            difficulty = self.difficulty_at(0)
        common = {"channel": self.channel, "difficulty": difficulty,
                  "control_hz": self.control_hz, "estimator": self.estimator}
        if self.is_event_env:
            ladder = ({"ladder": self.ladder, "level": self.start_level}
                      if self.ladder is not None and not evaluation else {})
            return {**common, "curriculum": self.curriculum and not evaluation,
                    **ladder, **self.env_kwargs}
        return {**common, **self.env_kwargs}

    def validation_env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` keyword arguments of the model-selection env: the evaluation env's,
        on the run's ladder if it has one (each course's level from ``eval_levels``, set by
        ``agents.rollout.validation_summary``)."""
        kwargs = self.env_make_kwargs(evaluation=True)
        if self.ladder is not None:
            kwargs.update(ladder=self.ladder, level=self.eval_levels[0])
        return kwargs

    def difficulty_at(self, timestep: int) -> float:
        """The curriculum's difficulty after ``timestep`` env steps (an event env's
        curriculum starts at ``curriculum_start`` and then follows the env's own rule)."""
        if not self.curriculum:
            return self.difficulty
        if self.is_event_env:
            return self.curriculum_start
        progress = min(1.0, timestep / (self.curriculum_fraction * self.timesteps))
        return self.curriculum_start + progress * (self.difficulty - self.curriculum_start)


def package_versions() -> dict[str, str]:
    versions = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in TRACKED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def save_run_config(run_dir: Path, config: TrainConfig, layout_signature: dict,
                    argv: list[str] | None = None) -> None:
    payload = {"config": dataclasses.asdict(config), "observation_layout": layout_signature,
               "versions": package_versions(), "argv": argv}
    run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(run_dir / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps(payload, indent=2))


def config_from_record(saved: dict[str, Any]) -> TrainConfig:
    """A ``TrainConfig`` from its saved fields (a run config's ``"config"``). Configs saved
    before v0's ``impact_obs`` became ``channel`` hold both keys: ``impact_obs`` is a v0
    run's channel (its ``channel`` was the unused default) and unused on an event env.
    Configs saved before ``control_hz`` was a field ran at 1 kHz (``LEGACY_CONTROL_HZ``),
    and load so: a policy runs at the rate it was trained at. Configs saved before
    ``estimator`` was a field ran the paper's ANN + UKF (``PAPER_ESTIMATOR``), and load so:
    a policy reads the estimate it was trained on."""
    import quadenv

    saved = dict(saved)
    # Runs saved before the rate was a field were trained at 1 kHz, 40 Hz.
    saved.setdefault("control_hz", LEGACY_CONTROL_HZ)
    saved.setdefault("estimator", PAPER_ESTIMATOR)
    legacy = saved.pop("impact_obs", None)
    event_env = saved.get("env_id", TrainConfig.env_id) in quadenv.EVENT_ENV_IDS
    if legacy is not None and not event_env:
        saved["channel"] = legacy
    return TrainConfig(**saved)


def load_run_config(run_dir: Path) -> tuple[TrainConfig, dict]:
    """(config, the whole saved record) of a run folder."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: not a run folder written by train_rl.py")
    record = json.loads(path.read_text())
    try:
        return config_from_record(record["config"]), record
    except (KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a valid run config ({err})") from None


def best_blind_path() -> Path:
    """The package's best blind constants (``agents/data/best_blind.json``)."""
    return Path(str(resources.files("agents") / "data" / BEST_BLIND_FILE))


def best_blind_action(terrain: str = "mixed", path: Path | None = None
                      ) -> tuple[float, float, float]:
    """The best constant blind action on ``terrain`` (clearance, step length, touchdown
    offset in [-1, 1], every leg) as ``quadimpact-blind-baseline --ship`` wrote it to
    ``path`` (default: the package's ``best_blind_path``); the file names the search's
    results and validation courses it came from."""
    path = Path(path) if path is not None else best_blind_path()
    best = json.loads(path.read_text())["best"]
    if terrain not in best:
        raise ValueError(f"{path} has no best blind constant for {terrain!r} (only "
                         f"{sorted(best)}); ship a search over it: quadimpact-blind-baseline "
                         "--terrains ... --ship")
    return tuple(float(v) for v in best[terrain])


def best_blind_constants(path: Path, terrains: tuple[str, ...]) -> dict[str, list[float]]:
    """The best constant per terrain in a blind-baseline search's report
    (``quadimpact-blind-baseline``): its folder or its results.json / results.json.gz."""
    try:
        test = read_results(path)["test"]
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} not found: run quadimpact-blind-baseline first (or "
                                "pass --blind-baseline with its report folder)") from None
    missing = [t for t in terrains if t not in test]
    if missing:
        raise ValueError(f"{path} has no best constant for {missing}; rerun "
                         "quadimpact-blind-baseline with --terrains " + " ".join(terrains))
    return {t: test[t]["best blind constant"]["candidate"] for t in terrains}
