"""Atomic file output: write to a temporary file in the same folder, then rename.

A write that is killed half-way leaves the previous file intact; readers never
see a half-written file. The finished file gets the permissions an ordinary
``open(path, "w")`` would give (0666 minus the process umask), not the 0600
of the temporary file.
"""
from __future__ import annotations

import contextlib
import os
import tempfile


def _umask() -> int:
    """The process umask (read by setting and restoring it; there is no getter)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path next to ``path``; on success rename it over ``path``."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
