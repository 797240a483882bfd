"""Stable-Baselines3 agents on the QuadImpact envs: kept thin on purpose. The research
questions asked with them (the arms study, the blind baseline, the pilots) live above, in
``studies``; nothing here imports it.

config.py     the run configuration (saved with package versions in every run folder); the
              best blind constant per terrain the main job's zero action means
              (``best_blind_action``, read from ``data/best_blind.json``)
factory.py    vectorised, normalised envs; saving policies; the observation-layout check
callbacks.py  curriculum, held-out evaluation keeping the best policy, throughput
progress.py   a light progress bar
train_cli.py  ``quadimpact-train`` / ``train_rl.py``: the main job's options
training.py   ``train``: what the training command and the studies call
rollout.py    episode statistics of a policy on seeded courses; the constant and zero
              actions; the course seed bases and the spawn context, each defined here once
policy.py     a saved policy as ``obs -> action`` for one env
evaluate.py   ``quadimpact-evaluate``: policy vs nominal gait (or the nominal gait alone)
eval_worker.py  held-out evaluations in their own process while training goes on
pretrained/   the shipped policy (``quadimpact-evaluate --pretrained``)
data/         ``best_blind.json``: ``quadimpact-blind-baseline --ship``'s pick per terrain

study.py, ship.py, pilots.py, leveling_pilot.py, scripted.py, blind_baseline.py: tombstones
of the modules that moved to ``studies`` in 0.2.0 (``agents._moved``); they import nothing
from it.
"""
