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
eval_worker.py  held-out evaluations in their own process while training goes on
study.py      ``python -m agents.study``: does the estimate help? the arms on the event env,
              resumable run by run, local or Ray
study_stats.py   crossed bootstrap over seeds and courses, Welch and paired t-tests
study_report.py  the study's table, tests, targets and learning curves
study_figures.py the frame strip of a policy reacting to an obstacle it hit
study_archive.py the study's runs kept in git (results/study/runs): archive, restore, recover
pilots.py     ``python -m agents.pilots``: RecurrentPPO and TQC against PPO, one seed each
ship.py       ``python -m agents.ship``: the study's best-validation estimated seed becomes
              the shipped policy, with its test scores against both baselines
blind_baseline.py  ``quadimpact-blind-baseline``: the best constant blind action per terrain
scripted.py   ``quadimpact-scripted``: a scripted controller on the event env, per channel
leveling_pilot.py  ``python -m agents.leveling_pilot``: the IMU leveling reflex against
              the falls on steps, off and on over the same test courses
pretrained/   the shipped policy (``quadimpact-evaluate --pretrained``)
"""
