"""Moved to ``studies.leveling_pilot`` in 0.2.0: run ``python -m studies.leveling_pilot``.

A tombstone (``agents._moved``): run, it says so and exits with status 2; imported, it
raises ImportError. It imports nothing from ``studies``.
"""

from agents._moved import tombstone

tombstone("agents.leveling_pilot", "studies.leveling_pilot", __name__)
