"""Moved to ``studies.scripted`` in 0.2.0: run ``python -m studies.scripted``.

A tombstone (``agents._moved``): run, it says so and exits with status 2; imported, it
raises ImportError. It imports nothing from ``studies``.
"""

from agents._moved import tombstone

tombstone("agents.scripted", "studies.scripted", __name__, "quadimpact-scripted")
