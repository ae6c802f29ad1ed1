"""Shared test helper: a progress meter that sends a real signal to this process mid-run."""
import contextlib
import os

from fibrejax.progress import NullMeter


class SignalAt(NullMeter):
    """A meter whose bar of phase ``label`` sends ``signum`` to this process at update ``at``."""

    def __init__(self, label, signum, at):
        self.label, self.signum, self.at, self.n = label, signum, at, 0

    @contextlib.contextmanager
    def phase(self, label, total, unit=""):
        meter = self

        class Bar:
            def update(self, done, **fields):
                if label == meter.label:
                    meter.n += 1
                    if meter.n == meter.at:
                        os.kill(os.getpid(), meter.signum)
        yield Bar()


def velocities_written(path) -> int:
    """How many finished velocities the results file at ``path`` holds (0: none, or no file
    yet). The file is written atomically (renamed once complete), so a poll never reads half
    of one; it is first written once the bed is deposited, with no velocity."""
    import h5py
    try:
        with h5py.File(path, "r") as f:
            return len(f["summary/U"]) if "summary/U" in f else 0
    except (OSError, KeyError):
        return 0
