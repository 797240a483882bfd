"""Moved to ``studies.arms`` in 0.2.0: run ``python -m studies.arms``.

A tombstone (``agents._moved``): run, it says so and exits with status 2; imported, it
raises ImportError. It imports nothing from ``studies``.
"""

from agents._moved import tombstone

tombstone("agents.study", "studies.arms", __name__, "quadimpact-study")
