# rl-zoo3 hyperparameters for PPO on QuadImpact-v0 (a demo: set n_timesteps to a few
# hundred thousand to learn something). Run from the repository root:
#
#   pip install -c constraints.txt -e . rl_zoo3==2.9.2 requests  # requests: for enjoy
#   python -m rl_zoo3.train --algo ppo --env QuadImpact-v0 --gym-packages quadenv \
#       -conf examples/rl_zoo3_ppo.yml -f runs/zoo
#   python -m rl_zoo3.enjoy --algo ppo --env QuadImpact-v0 --gym-packages quadenv \
#       -f runs/zoo --exp-id 1 -n 800 --no-render
#
# The values follow agents/config.py's PPO_DEFAULTS (the project's own runs), except
# n_steps (1024 per env instead of 2048), so that a short demo makes more than one update.
QuadImpact-v0:
  n_envs: 2  # one per core; rl-zoo3 uses DummyVecEnv unless --vec-env subproc
  n_timesteps: !!float 2e4
  policy: 'MlpPolicy'
  normalize: true  # VecNormalize of observations and rewards, with the gamma below
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  learning_rate: !!float 1e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
