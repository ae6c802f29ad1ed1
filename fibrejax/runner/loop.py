"""The one host loop over compiled chunks, for the DEM-only and the coupled runs alike.

Between chunks (never inside one) the loop

1. redoes a chunk whose neighbour table overflowed from the chunk's start with a
   regrown table (a dropped contact is never accepted);
2. checks the new state (``program.check``: non-finite values, runaway energy),
   raising :class:`fibrejax.errors.SimulationError`; the last good state is
   whatever the hooks saved before;
3. calls each hook with a :class:`ChunkReport` (progress meters, samplers,
   checkpoint writers: the jobs' business, not the loop's);
4. stops early when ``stop(report)`` is true (e.g. a settled bed);
5. raises :class:`fibrejax.runner.Interrupted` when the interrupt flag is set
   (after the hooks, so the chunk's state has been seen and saved).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterable

from ..errors import SimulationError
from .interrupt import InterruptFlag
from .scan import SaveAt, concatenate_records, run_chunk


@dataclasses.dataclass
class ChunkReport:
    """What a hook sees after a good chunk.

    Attributes:
      state: the state at the end of the chunk.
      records: this chunk's records (dict name -> arrays with a leading record axis).
      steps_done: steps done in this call of :func:`advance` so far.
      steps_total: steps asked for.
      regrown: how many times this chunk's neighbour table had to be regrown.
    """

    state: Any
    records: dict
    steps_done: int
    steps_total: int
    regrown: int = 0


@dataclasses.dataclass
class RunResult:
    """Result of :func:`advance`: final state, all records joined, steps done, stopped early."""

    state: Any
    records: dict
    steps: int
    stopped: bool


def advance(program, state, n_steps: int, *, chunk: int, save: SaveAt | None = None,
            hooks: Iterable[Callable[[ChunkReport], None]] = (),
            stop: Callable[[ChunkReport], bool] | None = None,
            interrupt: InterruptFlag | None = None, max_regrow: int = 8,
            keep_records: bool = True, remat: bool = False) -> RunResult:
    """Run ``n_steps`` steps of ``program`` from ``state`` as a host loop over chunks.

    Args:
      program: a :mod:`fibrejax.runner.programs` program (DEMProgram, CoupledProgram).
      state: its state.
      n_steps: steps to run (>= 0).
      chunk: steps per compiled chunk (>= 1); the last chunk may be shorter. Chunks
        of equal length share one compilation.
      save: what to record inside the chunks (:class:`SaveAt`), or None.
      hooks: called in order after every good chunk with a :class:`ChunkReport`.
      stop: after the hooks; True ends the run early (``RunResult.stopped``).
      interrupt: an :class:`InterruptFlag`; when set, Interrupted is raised after the hooks.
      max_regrow: regrowths of the neighbour table allowed for one chunk.
      keep_records: False drops the records after the hooks have seen them (long runs).
      remat: checkpoint the steps inside each chunk (reverse-mode memory; see scan_steps).
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1 (steps), got {chunk!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
        raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
    hooks = tuple(hooks)
    kept: list[dict] = []
    done = 0
    stopped = False
    while done < n_steps:
        todo = min(chunk, n_steps - done)
        start = state
        for regrown in range(max_regrow + 1):
            new, rec = run_chunk(program, start, todo, save, remat)
            if not program.overflowed(new):
                break
            start = program.regrow(start)
        else:
            raise SimulationError(f"the neighbour table kept overflowing after {max_regrow} "
                                  "regrowths in one chunk: the bed is compressing without "
                                  "bound; reduce dem.dt_fraction or check the moduli")
        program.check(new, done + todo)
        state, done = new, done + todo
        report = ChunkReport(state=state, records=rec, steps_done=done, steps_total=n_steps,
                             regrown=regrown)
        for hook in hooks:
            hook(report)
        if keep_records and rec:
            kept.append(rec)
        if stop is not None and stop(report):
            stopped = True
        if interrupt is not None:
            interrupt.raise_if_set()
        if stopped:
            break
    return RunResult(state=state, records=concatenate_records(kept), steps=done, stopped=stopped)
