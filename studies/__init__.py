"""The research questions the project asks, each above the library it uses (``agents``,
``quadenv``, ``estimator``); nothing imports this package.

common.py          what the studies share: terrains, seed bases and the spawn context (from
                   ``agents.rollout``), per-course rows, local/Ray execution, training
                   rates, the checkout's results folder. It imports no sibling
stats.py           every statistic: bootstrap intervals over courses, the crossed
                   seed-by-course bootstrap, Welch and paired t-tests
arms/              ``python -m studies.arms`` (``quadimpact-study``): does the estimate help?
                   the arms on the event env, resumable run by run, local or Ray
                   (design <- archive, figures <- report <- run)
blind_baseline.py  ``quadimpact-blind-baseline``: the best constant blind action per terrain;
                   ``--ship`` writes its pick to the package's ``agents/data/best_blind.json``
scripted.py        ``quadimpact-scripted``: a scripted controller on the event env, per channel
pilots.py          ``python -m studies.pilots``: RecurrentPPO and TQC against PPO, one seed
                   each
ship.py            ``python -m studies.ship``: the arms study's best-validation estimated seed
                   becomes the shipped policy, with its test scores against both baselines
leveling_pilot.py  ``python -m studies.leveling_pilot``: the IMU leveling reflex against the
                   falls on steps, off and on over the same test courses
"""
