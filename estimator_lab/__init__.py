"""The estimator's lab: tools that drive the simulated robot to build and judge the estimator.

collect.py           no-load data from the hung robot (``quadimpact-collect``)
scenarios.py         seeded swings into ground and obstacles, and contact-free swings
inverse_dynamics.py  PyBullet's inverse dynamics: the model-based baseline detector
report.py            the estimator against PyBullet's contact forces (``quadimpact-report``)
example_log.py       the shipped example robot log (``quadimpact-example-log``)
demo.py              a first look in seconds (``quadimpact-demo``)

Depends on ``quadenv`` (the simulator) and ``estimator`` (the method); neither imports it.
"""
