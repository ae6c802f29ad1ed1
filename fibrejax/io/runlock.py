"""One run at a time in an output folder: a lock file, a safe ``--overwrite``, no litter.

:func:`lock_folder` takes ``<folder>/.fibrejax.lock`` with ``flock`` (the kernel drops it
when the process ends, ``kill -9`` included, so the lock of a dead run is taken over
without anyone removing it) and writes the holder's pid, host and start time into it; a
second run into the folder while the first is going is refused with
:class:`FolderInUse`, naming that pid. Where the file system has no ``flock``, the pid in
the file decides: a live process on this host holds the folder, a dead one's lock is
taken over.

:class:`OverwriteBackup` is what ``--overwrite`` does with the old run's files: they are
moved into ``<folder>/.overwritten/`` (a rename, nothing copied) and deleted only once
the new run has written a run file of its own; a new run that stops before that (a
refusal found while it starts, Ctrl-C, ``kill -9``) gets them moved back, at once or by
the next run into the folder.

:func:`remove_orphans` deletes the ``.tmp-*`` files of atomic writes
(:mod:`fibrejax.io.atomic`) that a killed process left, under the lock.
"""
from __future__ import annotations

import os
import shutil
import socket
import time

from ..errors import ConfigError

LOCK = ".fibrejax.lock"
BACKUP = ".overwritten"
TMP_PREFIX = ".tmp-"


class FolderInUse(ConfigError):
    """The output folder is held by another run that is still going."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _holder(fd: int) -> tuple[int | None, str]:
    """(pid, host) written in the lock file open as ``fd`` (None when unreadable)."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        fields = os.read(fd, 4096).decode("utf-8", "replace").split()
        return int(fields[0]), fields[1] if len(fields) > 1 else ""
    except (OSError, ValueError, IndexError):
        return None, ""


def _refuse(folder: str, pid, host: str) -> FolderInUse:
    who = f"pid {pid}" + (f" on {host}" if host and host != socket.gethostname() else "") \
        if pid is not None else "another process"
    return FolderInUse("--out", f"{folder} is in use by a run that is still going ({who}): "
                                "wait for it to end, or choose another folder")


class FolderLock:
    """A held lock of a folder; :meth:`release` (or the end of the process) frees it."""

    def __init__(self, path: str, fd: int):
        self.path, self.fd = path, fd

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.remove(self.path)          # while still held: nobody takes a file being removed
        except OSError:
            pass
        os.close(self.fd)                 # closing drops the flock
        self.fd = None


def lock_folder(folder: str) -> FolderLock:
    """Take the folder's lock (the folder must exist); FolderInUse if a live run holds it."""
    import fcntl
    path = os.path.join(folder, LOCK)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid, host = _holder(fd)
            os.close(fd)
            raise _refuse(folder, pid, host) from None
        except OSError:                    # no flock here: the pid in the file decides
            pid, host = _holder(fd)
            if pid is not None and pid != os.getpid() and host == socket.gethostname() \
                    and _alive(pid):
                os.close(fd)
                raise _refuse(folder, pid, host) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:                       # removed by its holder between open and flock
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()} {socket.gethostname()} "
                     f"{time.strftime('%Y-%m-%dT%H:%M:%S')}\n".encode())
        return FolderLock(path, fd)


def remove_orphans(folder: str) -> list[str]:
    """Delete the ``.tmp-*`` files of interrupted atomic writes in ``folder`` (call it with
    the folder's lock held: no write of this folder is in flight then); their names."""
    gone = []
    for name in sorted(os.listdir(folder)):
        p = os.path.join(folder, name)
        if name.startswith(TMP_PREFIX) and os.path.isfile(p) and not os.path.islink(p):
            os.remove(p)
            gone.append(name)
    return gone


class OverwriteBackup:
    """The files of the run ``--overwrite`` replaces, kept aside until the new run has
    written a run file (see the module docstring).

    Args:
      folder: the run folder (locked by the caller).
      run_files: the names whose presence means the folder holds a run.
    """

    def __init__(self, folder: str, run_files):
        self.folder, self.run_files = folder, tuple(run_files)
        self.path = os.path.join(folder, BACKUP)

    def _new_run_written(self) -> bool:
        return any(os.path.exists(os.path.join(self.folder, n)) for n in self.run_files)

    def recover(self) -> None:
        """A backup left by a run that ended without cleaning up (``kill -9``): moved back
        if that run wrote no run file of its own, else deleted (that run replaced it)."""
        if os.path.isdir(self.path):
            self.finish(restore=not self._new_run_written())

    def move_aside(self, names) -> None:
        """Move the files ``names`` of the folder (those present) into the backup."""
        present = [n for n in names if os.path.lexists(os.path.join(self.folder, n))]
        if not present:
            return
        os.makedirs(self.path, exist_ok=True)
        for n in present:
            os.replace(os.path.join(self.folder, n), os.path.join(self.path, n))

    def finish(self, restore: bool | None = None) -> None:
        """Put the old files back (``restore``; default: when the new run wrote no run file),
        else delete them."""
        if not os.path.isdir(self.path):
            return
        if restore is None:
            restore = not self._new_run_written()
        if restore:
            for n in os.listdir(self.path):
                os.replace(os.path.join(self.path, n), os.path.join(self.folder, n))
        shutil.rmtree(self.path, ignore_errors=True)
