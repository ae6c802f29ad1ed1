"""Progress meters: a small interface, a tqdm bar and a silent one (cf. diffrax's progress_meter).

A job opens one meter per phase::

    with meter.phase("deposition", total=0.3, unit="s") as bar:
        ...
        bar.update(done, loss=1.2e-3)     # done in the phase's unit; extra fields shown
        meter.message("settled")          # printed on its own line, never on the bar's

The runner knows nothing of meters: the jobs turn chunk reports into
``update`` calls through a hook (:func:`meter_hook`).
"""
from __future__ import annotations

import contextlib
import sys


class _NullBar:
    def update(self, done: float, **fields) -> None:
        pass


class NullMeter:
    """No output at all (tests, batch jobs, the Python API by default)."""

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


def meter_hook(bar, scale: float = 1.0, offset: float = 0.0, fields=None):
    """A runner hook that moves ``bar`` to offset + scale * steps_done after each chunk.

    ``fields(report) -> dict`` adds values to the bar (e.g. the loss, the bed height).
    """
    def hook(report):
        extra = fields(report) if fields is not None else {}
        bar.update(offset + scale * report.steps_done, **extra)
    return hook
