"""The simulator side: the quadruped in PyBullet, its motors, gait, data collection and
evaluation against PyBullet's contact forces. Imports ``estimator``, never the reverse."""
