"""Quiet logs: a tqdm bar on a terminal, plain lines elsewhere (fibrejax/progress.py).

Where the output is not a terminal (CI, a batch log) a phase writes one line when it
starts, one at most every ``interval`` seconds of wall clock, and one when it ends, however
often the job updates it; the command line picks the meter by the stream."""
import io

import pytest

from _beds import TINY_DRY

from fibrejax import set_precision
from fibrejax.cli import main
from fibrejax.progress import LineMeter, TqdmMeter, console_meter


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_lines_every_interval_and_per_phase():
    out, clock = io.StringIO(), _Clock()
    meter = LineMeter(out, interval=10.0, clock=clock)
    with meter.phase("fluidization", total=95, unit="chunks") as bar:
        for i in range(1, 96):          # one update per second of wall clock
            clock.now = float(i)
            bar.update(i, U=0.3, dp=41.25)
    lines = out.getvalue().splitlines()
    # the start, t = 10, 20, ..., 90 s, the end: 1 + 9 + 1
    assert len(lines) == 11, lines
    assert lines[0] == "fluidization: started (95 chunks)"
    assert lines[1] == "fluidization: 10/95 chunks (11 %), 10 s, U=0.3, dp=41.25"
    assert lines[-1] == "fluidization: ended at 95/95 chunks (100 %), 95 s, U=0.3, dp=41.25"
    assert "\r" not in out.getvalue()


def test_many_fast_updates_write_two_lines_and_messages_their_own():
    # the quickstart's ~430 bar updates: a bar redrawn into a file writes each of them
    out = io.StringIO()
    meter = LineMeter(out)                      # the real clock: this loop takes well under 10 s
    with meter.phase("deposition", total=0.3, unit="s") as bar:
        for i in range(430):
            bar.update(0.3 * i / 429, rms=0.01)
        meter.message("deposition: settled")
    assert out.getvalue().splitlines() == [
        "deposition: started (0.3 s)", "deposition: settled",
        "deposition: ended at 0.3/0.3 s (100 %), 0 s, rms=0.01"]


def test_console_meter_follows_the_stream():
    class Terminal(io.StringIO):
        def isatty(self):
            return True
    assert isinstance(console_meter(io.StringIO()), LineMeter)
    assert isinstance(console_meter(Terminal()), TqdmMeter)




def test_the_command_line_gives_a_log_the_line_meter(tmp_path, capsys, monkeypatch):
    # what the job is handed where stderr is not a terminal (here: captured by pytest)
    import fibrejax.jobs as jobs
    got = {}

    def fake_run_job(cfg, out, meter, **kwargs):
        got["meter"] = meter
        with meter.phase("deposition", total=0.004, unit="s") as bar:
            bar.update(0.004)

    monkeypatch.setattr(jobs, "run_job", fake_run_job)
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_DRY)
    try:
        assert main(["run", str(cfg), "--out", str(tmp_path / "run")]) == 0
    finally:
        set_precision("float64")
    assert isinstance(got["meter"], LineMeter)
    assert capsys.readouterr().err.splitlines()[-2:] == [
        "deposition: started (0.004 s)", "deposition: ended at 0.004/0.004 s (100 %), 0 s"]


@pytest.mark.slow
def test_a_run_into_a_log_writes_lines_not_bars(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_DRY)
    try:
        assert main(["run", str(cfg), "--out", str(tmp_path / "run")]) == 0
    finally:
        set_precision("float64")
    err = capsys.readouterr().err       # captured: not a terminal
    assert "\r" not in err
    phase = [line for line in err.splitlines()
             if line.startswith("deposition: ") and "settled" not in line]
    assert phase[0].startswith("deposition: started") and phase[-1].startswith("deposition: ended")
    assert len(phase) <= 4, phase       # a few seconds of run: no line per chunk
