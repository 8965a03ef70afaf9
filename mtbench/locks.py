"""A folder lock held by one process: an flock on a file that names the holder's pid."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable
from pathlib import Path


@contextlib.contextmanager
def pid_lock(path: Path, busy: Callable[[str], Exception]):
    """Hold an exclusive flock on ``path`` (which then holds this process's pid) for the body. The OS drops it
    when the process ends, however it ends. If another process holds it, raise ``busy(its pid)`` at once,
    before anything is read or written."""
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            raise busy(f.read().strip() or "unknown") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield
