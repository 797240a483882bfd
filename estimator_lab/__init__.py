"""The estimator's lab: tools that drive the simulated robot to build and judge the estimator.

collect.py           no-load data from the hung robot (``quadimpact-collect``)
scenarios.py         seeded swings into ground and obstacles, and contact-free swings
inverse_dynamics.py  PyBullet's inverse dynamics: the model-based baseline detector
report.py            the estimator against PyBullet's contact forces (``quadimpact-report``)
in_env.py            the estimator in the walking env (``quadimpact-evaluate-in-env``)
example_log.py       the shipped example robot log (``quadimpact-example-log``)
demo.py              a first look in seconds (``quadimpact-demo``)

Depends on ``quadenv`` (the simulator), ``estimator`` (the method) and, for the shipped
policy in the in-env evaluation, ``agents``; none of them imports it.
"""
