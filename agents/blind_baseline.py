"""Moved to ``studies.blind_baseline`` in 0.2.0: run ``python -m studies.blind_baseline``.

A tombstone (``agents._moved``): run, it says so and exits with status 2; imported, it
raises ImportError. It imports nothing from ``studies``.
"""

from agents._moved import tombstone

tombstone("agents.blind_baseline", "studies.blind_baseline", __name__, "quadimpact-blind-baseline")
