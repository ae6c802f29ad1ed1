"""Compiled chunks of steps with observers recorded at a cadence (cf. diffrax's SaveAt).

A *program* (:mod:`.programs`) is a pytree with a ``step(state, ctx) -> (state,
aux)`` method and a ``prepare(state) -> ctx`` method (work done once per
chunk, e.g. the mapping of a frozen bed); ``aux`` is what the step knows
besides the new state (the DEM's wall forces, the coupling's exchange).
An *observer* is a function ``fn(state, aux, program) -> pytree of arrays``;
:class:`SaveAt` names observers and the number of steps between records.
Observers should be module-level functions or frozen dataclasses (hashable,
equal by value), so that a new SaveAt with the same observers reuses the
compiled chunk.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class SaveAt:
    """Record ``fns`` after every ``every``-th step of a run.

    Attributes:
      every: steps between records (>= 1); a record is taken after the step.
      fns: ((name, observer), ...); observer(state, aux, program) -> pytree.
    """

    every: int = 1
    fns: tuple = ()

    def __post_init__(self):
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ValueError(f"SaveAt.every must be an integer >= 1 (steps), got {self.every!r}")
        names = [n for n, _ in self.fns]
        if len(set(names)) != len(names):
            raise ValueError(f"SaveAt observer names must be unique, got {names}")

    @staticmethod
    def of(every: int, **fns: Callable) -> "SaveAt":
        """SaveAt.of(10, energy=observers.energies, height=observers.bed_height)."""
        return SaveAt(every=every, fns=tuple(fns.items()))

    def observe(self, state, aux, program) -> dict:
        return {name: fn(state, aux, program) for name, fn in self.fns}


def _zeros_like_shape(tree):
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), tree)


def scan_steps(step: Callable, state, n_steps: int, save: SaveAt | None = None,
               program=None, remat: bool = False):
    """``n_steps`` of ``step(state) -> (state, aux)`` in ``lax.scan``, recording ``save``.

    With ``save``, the steps run in blocks of ``save.every`` and the observers
    are evaluated on the state (and the last step's aux) at the end of each
    block; ``n_steps % save.every`` trailing steps run unrecorded. With
    ``remat``, every step and every block is wrapped in ``jax.checkpoint``, so
    reverse-mode memory grows like (blocks + steps per block) states instead of
    every intermediate of every step.

    Returns (state, records): records is a dict name -> pytree with leading axis
    n_steps // save.every ({} without save).
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
        raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
    ck = jax.checkpoint if remat else (lambda f: f)

    @ck
    def one(s, _):
        return step(s)[0], None

    def plain(s, n):
        return jax.lax.scan(one, s, None, length=n)[0] if n else s

    if save is None or not save.fns:
        return plain(state, n_steps), {}
    blocks, tail = divmod(n_steps, save.every)
    aux0 = _zeros_like_shape(jax.eval_shape(step, state)[1])

    @ck
    def one_aux(carry, _):
        s, _a = carry
        return step(s), None

    @ck
    def block(s, _):
        s, aux = jax.lax.scan(one_aux, (s, aux0), None, length=save.every)[0]
        return s, save.observe(s, aux, program)

    state, records = jax.lax.scan(block, state, None, length=blocks)
    return plain(state, tail), records


@functools.partial(jax.jit, static_argnames=("n_steps", "save", "remat"))
def run_chunk(program, state, n_steps: int, save: SaveAt | None = None, remat: bool = False):
    """One compiled chunk: ``program.prepare`` once, then :func:`scan_steps` of its step.

    ``program`` is a pytree (its static fields fix the compiled program, its
    leaves are traced: parameters, time step), so sweeping a parameter reuses
    the compilation. Returns (state, records).
    """
    ctx = program.prepare(state)
    return scan_steps(lambda s: program.step(s, ctx), state, n_steps, save, program, remat)


def concatenate_records(chunks: list[dict]) -> dict[str, Any]:
    """Records of successive chunks joined along their leading (record) axis."""
    chunks = [c for c in chunks if c]
    if not chunks:
        return {}
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *chunks)
