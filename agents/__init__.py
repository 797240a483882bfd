"""Stable-Baselines3 agents on the QuadImpact envs: kept thin on purpose.

config.py     the run configuration (saved with package versions in every run folder)
factory.py    vectorised, normalised envs; saving policies; the observation-layout check
callbacks.py  curriculum, held-out evaluation keeping the best policy, throughput
progress.py   a light progress bar
train_cli.py  ``quadimpact-train`` / ``train_rl.py``: the main job's options
training.py   ``train``: what the training command and the study call
rollout.py    episode statistics of a policy on seeded courses
policy.py     a saved policy as ``obs -> action`` for one env
evaluate.py   ``quadimpact-evaluate``: policy vs nominal gait (or the nominal gait alone)
study.py      ``quadimpact-study``: does the impact estimate help? (local or Ray)
pretrained/   the shipped policy (``quadimpact-evaluate --pretrained``)
"""
