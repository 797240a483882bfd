"""Tombstones of the research modules that moved from ``agents`` to ``studies`` in 0.2.0.

Each old module (``agents.study`` and the rest) calls ``tombstone``: run as
``python -m agents.NAME`` it says where the command went and exits with status 2; imported,
it raises ``ImportError`` with the same message. It imports nothing from ``studies``: the
library never loads research code. (The tombstones go in the release after 0.2.0.)
"""

from __future__ import annotations

import sys


def tombstone(old: str, new: str, name: str, command: str | None = None) -> None:
    """The old module ``old`` moved to ``new`` (``python -m new``, or the console script
    ``command``); ``name``: the calling module's ``__name__``."""
    script = f" (or {command})" if command else ""
    message = (f"{old} moved to {new} in 0.2.0: run `python -m {new} ...`{script}; "
               f"import from {new}")
    if name == "__main__":
        print(message, file=sys.stderr)
        sys.exit(2)
    raise ImportError(message)
