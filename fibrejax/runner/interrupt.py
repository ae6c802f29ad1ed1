"""Ctrl-C and SIGTERM as requests to stop at the next chunk boundary.

A scheduler's ``scancel``, ``timeout`` or a container stop sends SIGTERM; a user
presses Ctrl-C (SIGINT). Inside :func:`deferred_interrupts` both only set a
flag; :func:`fibrejax.runner.advance` finishes the chunk in flight, runs its
hooks (so the job can write a checkpoint of a consistent state) and raises
:class:`Interrupted`. A second signal of the same kind while the flag is set
stops at once (the user insists). Outside the main thread (where Python cannot
install handlers) signals keep their default behaviour.
"""
from __future__ import annotations

import contextlib
import signal
import threading


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop (SIGINT or SIGTERM); ``signum`` says which."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class InterruptFlag:
    """Set by a signal handler, read by the host loop between chunks."""

    def __init__(self):
        self.signum: int | None = None

    @property
    def set(self) -> bool:
        return self.signum is not None

    def raise_if_set(self) -> None:
        if self.signum is not None:
            raise Interrupted(self.signum)


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def deferred_interrupts():
    """Yield an :class:`InterruptFlag` that SIGINT / SIGTERM set instead of stopping."""
    flag = InterruptFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag.signum == signum:          # asked twice: stop now
            raise Interrupted(signum)
        flag.signum = signum

    old = {s: signal.signal(s, handler) for s in _SIGNALS}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)
