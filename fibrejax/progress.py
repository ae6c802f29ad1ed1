"""Progress meters: a small interface, a tqdm bar, plain log lines and a silent one
(cf. diffrax's progress_meter).

A job opens one meter per phase::

    with meter.phase("deposition", total=0.3, unit="s") as bar:
        ...
        bar.update(done, loss=1.2e-3)     # done in the phase's unit; extra fields shown
        meter.message("settled")          # printed on its own line, never on the bar's

:func:`console_meter` picks the meter for a stream: a tqdm bar (:class:`TqdmMeter`) where
the stream is a terminal, plain lines (:class:`LineMeter`) where it is not (CI, a
cluster's batch log, a file), since a bar redrawn into a file writes every update.

The runner knows nothing of meters: the jobs turn its chunk reports into ``update``
calls in their own after-chunk hooks (fibrejax/jobs/deposition.py, fluidization.py).
"""
from __future__ import annotations

import contextlib
import sys
import time


class _NullBar:
    def update(self, done: float, **fields) -> None:
        pass


class NullMeter:
    """No output at all (tests, the Python API by default)."""

    @contextlib.contextmanager
    def phase(self, label: str, total: float, unit: str = ""):
        yield _NullBar()

    def message(self, text: str) -> None:
        pass


class _TqdmBar:
    def __init__(self, bar):
        self._bar = bar

    def update(self, done: float, **fields) -> None:
        self._bar.n = min(float(done), self._bar.total)
        if fields:
            self._bar.set_postfix({k: (f"{v:.4g}" if isinstance(v, float) else v)
                                   for k, v in fields.items()}, refresh=False)
        self._bar.refresh()


class TqdmMeter:
    """A tqdm bar per phase on stderr (elapsed, rate, ETA); messages through tqdm.write."""

    def __init__(self, file=None):
        self.file = file if file is not None else sys.stderr

    @contextlib.contextmanager
    def phase(self, label: str, total: float, unit: str = ""):
        from tqdm import tqdm

        fmt = ("{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} " + unit +
               " [{elapsed}<{remaining}{postfix}]")
        bar = tqdm(total=float(total), desc=label, file=self.file, bar_format=fmt,
                   dynamic_ncols=True, leave=True, mininterval=0.2)
        try:
            yield _TqdmBar(bar)
        finally:
            bar.close()

    def message(self, text: str) -> None:
        from tqdm import tqdm

        tqdm.write(text, file=self.file)


def _format_fields(fields: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in fields.items())


class _LineBar:
    def __init__(self, meter: "LineMeter", label: str, total: float, unit: str):
        self.meter, self.label, self.total = meter, label, float(total)
        self.unit = f" {unit}" if unit else ""
        self.start = meter.clock()
        self.last_line = self.start
        self.done, self.fields = 0.0, {}

    def _progress(self) -> str:
        pct = f" ({100 * self.done / self.total:.0f} %)" if self.total > 0 else ""
        extra = _format_fields(self.fields)
        return (f"{self.done:.4g}/{self.total:.4g}{self.unit}{pct}, "
                f"{self.meter.clock() - self.start:.0f} s" + (f", {extra}" if extra else ""))

    def update(self, done: float, **fields) -> None:
        self.done = min(float(done), self.total)
        self.fields.update(fields)
        now = self.meter.clock()
        if now - self.last_line >= self.meter.interval:
            self.last_line = now
            self.meter.message(f"{self.label}: {self._progress()}")


class LineMeter:
    """Plain lines for a stream that is not a terminal: one when a phase starts, one at most
    every ``interval`` seconds of wall clock while it runs (with the bar's fields), one when
    it ends; messages on lines of their own. ``clock`` (seconds) is for tests."""

    def __init__(self, file=None, interval: float = 10.0, clock=time.monotonic):
        self.file = file if file is not None else sys.stderr
        self.interval, self.clock = float(interval), clock

    @contextlib.contextmanager
    def phase(self, label: str, total: float, unit: str = ""):
        bar = _LineBar(self, label, total, unit)
        self.message(f"{label}: started ({bar.total:.4g}{bar.unit})")
        try:
            yield bar
        finally:
            self.message(f"{label}: ended at {bar._progress()}")

    def message(self, text: str) -> None:
        print(text, file=self.file, flush=True)


def _is_terminal(file) -> bool:
    isatty = getattr(file, "isatty", None)
    try:
        return bool(isatty()) if isatty is not None else False
    except (OSError, ValueError):          # a closed or detached stream
        return False


def console_meter(file=None, interval: float = 10.0):
    """The meter for ``file`` (default stderr): a tqdm bar on a terminal, plain lines
    every ``interval`` seconds (and per phase) elsewhere."""
    file = file if file is not None else sys.stderr
    return TqdmMeter(file) if _is_terminal(file) else LineMeter(file, interval)
