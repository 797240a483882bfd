"""PyBullet without its chatter: every module of ``quadenv`` and ``estimator_lab`` gets
``pybullet`` and its clients from here.

PyBullet's C code prints "pybullet build time: ..." (to stderr) when the module is imported
and "argv[0]=" (to stdout) at every client connect, below Python's ``sys.stdout`` and
``sys.stderr``, once in every worker process. The import here and ``connect`` run with file
descriptors 1 and 2 pointed at the null device for their duration only: Python's and C's
buffers are flushed before and after and the descriptors restored, so this works in
subprocess workers and under pytest's capture. Errors still arrive as Python exceptions.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C runtime reachable this way (Windows)
        pass


@contextlib.contextmanager
def quiet_output() -> Iterator[None]:
    """Send whatever is written to file descriptors 1 and 2 meanwhile to the null device."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    _flush_c_stdio()
    saved: list[tuple[int, int]] = []
    try:
        with open(os.devnull, "wb") as null:
            for fd in (1, 2):
                try:
                    saved.append((fd, os.dup(fd)))
                except OSError:  # no such descriptor (a detached process): nothing to hide
                    continue
                os.dup2(null.fileno(), fd)
        yield
    finally:
        _flush_c_stdio()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)


with quiet_output():
    import pybullet
    from pybullet_utils import bullet_client


def connect(gui: bool = False) -> bullet_client.BulletClient:
    """A new PyBullet physics client, DIRECT (or GUI), connected quietly."""
    with quiet_output():
        return bullet_client.BulletClient(
            connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


__all__ = ["bullet_client", "connect", "pybullet", "quiet_output"]
