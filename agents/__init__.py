"""Stable-Baselines3 agents on the QuadImpact envs: kept thin on purpose.

config.py     the run configuration (saved with package versions in every run folder)
factory.py    vectorised, normalised envs; saving policies; the observation-layout check
callbacks.py  curriculum, held-out evaluation keeping the best policy, throughput
progress.py   a light progress bar
training.py   ``train``: what ``train_rl.py`` calls
policy.py     a saved policy as ``obs -> action`` for one env
evaluate.py   ``quadimpact-evaluate RUN``: policy vs nominal gait on held-out courses
study.py      ``quadimpact-study``: does the impact estimate help? (local or Ray)
pretrained/   the shipped policy (``quadimpact-evaluate --pretrained``)
"""
