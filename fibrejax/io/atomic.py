"""Atomic file output: write to a temporary file in the same folder, then rename.

A write that is killed half-way leaves the previous file intact; readers never
see a half-written file. The finished file gets the permissions an ordinary
``open(path, "w")`` would give (0666 minus the process umask), not the 0600
of the temporary file.

A write that fails (a full disk, a folder made read-only) raises :class:`WriteError`, one
line that names the file and says the previous one is kept; the temporary file is removed.
HDF5 files are built in memory (:func:`atomic_h5`) and written to disk by Python in one
go, so a full disk is that one error, not the HDF5 library's failing writes (tracebacks
from its destructors, then a segmentation fault).
"""
from __future__ import annotations

import contextlib
import os
import tempfile
import uuid


class WriteError(OSError):
    """A file could not be written; the previous version of it (if any) is kept."""

    def __init__(self, errno: int | None, path: str, reason: str):
        super().__init__(errno, reason)
        self.path, self.reason = path, reason

    def __str__(self) -> str:
        return (f"cannot write {self.path}: {self.reason}; the previous "
                f"{os.path.basename(self.path)}, if any, is kept unchanged")


def _umask() -> int:
    """The process umask (read by setting and restoring it; there is no getter)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path next to ``path``; on success rename it over ``path``.
    An OSError while writing becomes :class:`WriteError` (one line, naming ``path``)."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    tmp = None
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
        os.close(fd)
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except WriteError:
        raise
    except OSError as e:
        raise WriteError(e.errno, path, e.strerror or str(e)) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_h5(path: str):
    """Yield a new HDF5 file (an open ``h5py.File``, held in memory) that becomes ``path``
    atomically when the block ends; nothing is written if the block raises."""
    import h5py
    # HDF5's own in-memory driver (no Python file object for the library to call back into)
    f = h5py.File(f"in-memory-{uuid.uuid4().hex}.h5", "w", driver="core", backing_store=False)
    try:
        yield f
        f.flush()
        image = f.id.get_file_image()
    finally:
        f.close()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as out:
            out.write(image)
