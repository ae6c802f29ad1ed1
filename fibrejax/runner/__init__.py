"""Running the engine: compiled chunks of steps, what they record, and the host loop around them.

Layers: the engine (dem/, cfd/, coupling/) defines one step; this package runs
many of them (a ``lax.scan`` per chunk, :mod:`.scan`), records what the caller
asks for at a cadence (:class:`SaveAt`, observers in :mod:`.observers`), and
drives chunks from the host (:func:`advance`: neighbour-table overflow redone
with a regrown table, non-finite and runaway checks, hooks for progress,
sampling and checkpoints, a stop condition, Ctrl-C/SIGTERM at chunk
boundaries). It knows nothing of files, configs or the screen: the jobs in
:mod:`fibrejax.jobs` pass that in as hooks. :mod:`.ensemble` runs the members of a
sweep as one batched program (vmapped, sharded over devices, failing members masked).
"""
from .ensemble import Ensemble, EnsembleProgram, MemberFailure, Single
from .interrupt import Interrupted, InterruptFlag, deferred_interrupts
from .loop import ChunkReport, RunResult, advance
from .programs import CoupledProgram, DEMProgram
from .scan import SaveAt, run_chunk, scan_steps

__all__ = ["SaveAt", "scan_steps", "run_chunk", "DEMProgram", "CoupledProgram", "advance",
           "ChunkReport", "RunResult", "Interrupted", "InterruptFlag", "deferred_interrupts",
           "Ensemble", "EnsembleProgram", "MemberFailure", "Single"]
