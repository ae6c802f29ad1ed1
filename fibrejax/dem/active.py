"""Evaluating a contact law only where it can act: the active entries, in skipped chunks.

Most entries of the pair list (and most spheres, for the walls) hold no contact:
the list reaches 2 r + skin, a contact needs < 2 r. On a CPU the contact passes
therefore evaluate the law only on the *active* entries, those that touch now or
touched at the last step, and give every other entry exactly the zero force and
empty history the law gives for delta <= 0. The active entries are listed in order
(:func:`active_index`: a running count and one scatter; :func:`selected_index`, the same
chunk by chunk over the pairs of a compact list) and taken in fixed-size chunks by
a two-level ``lax.scan`` whose chunks beyond the number of active entries are skipped by
``lax.cond`` (:func:`chunked`), so any number of contacts is handled with static shapes, the
cost follows the contact count, and the step stays differentiable (scan and cond,
no while loop). Under ``vmap`` (an ensemble) the conds test the batch's largest count
(:func:`fibrejax.batching.batch_max`), so they stay conds: the batch runs the chunks its
fullest member needs, and a chunk beyond a member's own count evaluates none of its
entries (no change to its forces or history).

On a GPU a cond costs a device-host round trip and a chunk a kernel launch, while
evaluating every entry is cheap: the passes then evaluate everything in one go, with
no loop and no cond (``evaluate="all"``, see :func:`default_evaluation`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..batching import batch_max

EVALUATIONS = ("active", "all")
MIN_CHUNK = 256        # entries per chunk (the law's ~100 intermediates stay in cache) ...
MAX_CHUNKS = 4096      # ... and at most this many chunks
# Entries closer than 2 r (1 + TOUCH_MARGIN) are selected: the selection uses a cheaper
# formula than the force law's, so it keeps a margin (the law itself decides contact).
TOUCH_MARGIN = 1e-4


def default_evaluation() -> str:
    """"active" on a CPU, "all" on an accelerator (decided when the step is traced)."""
    return "active" if jax.default_backend() == "cpu" else "all"


def resolve(evaluate: str) -> str:
    if evaluate == "auto":
        return default_evaluation()
    if evaluate not in EVALUATIONS:
        raise ValueError(f"evaluate must be 'auto' or one of {EVALUATIONS}, got {evaluate!r}")
    return evaluate


def chunking(n: int):
    """(chunk size, number of chunks) covering n entries (static)."""
    size = max(MIN_CHUNK, -(-n // MAX_CHUNKS))
    size = -(-size // 8) * 8
    return size, max(1, -(-n // size))


def running_count(select, columns: int = 16):
    """Inclusive running count of the True entries of the flat mask ``select`` [M] (int32)."""
    return prefix_sum(select.astype(jnp.int32), columns)


def prefix_sum(a, columns: int = 16):
    """Inclusive prefix sum of a 1-D integer array, from unrolled sums only.

    The array is cut in rows of ``columns`` entries: a running sum along the rows
    (``columns`` slices), the prefix sums of the row totals (the same, recursively),
    added back. XLA's cumsum is a tree of reduce-windows on a CPU, slow on long or
    short axes alike.
    """
    M = a.shape[0]
    if M <= columns:
        out, acc = [], jnp.zeros((), a.dtype)
        for c in range(M):
            acc = acc + a[c]
            out.append(acc)
        return jnp.stack(out) if out else a
    rows = -(-M // columns)
    tab = jnp.pad(a, (0, rows * columns - M)).reshape(rows, columns)
    tab = jax.lax.optimization_barrier(tab)   # else recomputed in every later column
    acc = tab[:, 0]
    along = [acc]
    for c in range(1, columns):
        acc = acc + tab[:, c]
        along.append(acc)
    before = prefix_sum(acc, columns) - acc
    return (jnp.stack(along, axis=1) + before[:, None]).reshape(-1)[:M]


def _append(index, n, select, first):
    """``index`` with the True entries of ``select`` (entries first, first + 1, ...)
    written in order from slot n, and n plus their number.

    One scatter of their running count: the selected entry of running count c goes to slot
    n + c - 1; an unselected one to a slot of its own past the end (dropped), so that the
    scatter's indices are unique, as it declares.
    """
    size, total = select.shape[0], index.shape[0]
    running = running_count(select)
    arange = jnp.arange(size, dtype=jnp.int32)
    slot = jnp.where(select, n + running - 1, total + arange)
    index = index.at[slot].set(first + arange, mode="drop", unique_indices=True)
    return index, n + running[-1]


def active_index(select, size: int, n_chunks: int):
    """The indices of the True entries of ``select`` [M], ascending, padded to
    size * n_chunks with the out-of-range index M; and their number.

    Chunk k of the pass reads slots k size .. (k + 1) size - 1 (:func:`chunk_of`), so an
    entry is found without a search (on the 10,368-sphere peer bed of
    benchmarks/bench_dem.py this took the pair pass from 3.0 to 1.5 ms per step against an
    unrolled bisection per chunk).
    """
    M = select.shape[0]
    empty = jnp.full((size * n_chunks,), M, jnp.int32)
    return _append(empty, jnp.int32(0), select, jnp.int32(0))


def selected_index(test, count, size: int, n_chunks: int, M: int):
    """:func:`active_index` of a mask that is only computed where it can be True: the
    entries below ``count`` of M (a compact list's pairs), chunk by chunk.

    ``test(k)`` is the mask [size] of the entries k size .. (k + 1) size - 1 (False past
    ``count`` and M); chunks past ``count`` are skipped (:func:`chunked`), so neither the
    test nor the running count and scatter touch the unused part of the list (on the
    peer bed 17k of its 62k entries: 0.32 -> 0.13 ms per step against the mask of all 62k
    entries and one scatter of its running count, float64, one device).
    """
    empty = jnp.full((size * n_chunks,), M, jnp.int32)

    def add(carry, k):
        index, n = carry
        return _append(index, n, test(k), k * size)

    return chunked((empty, jnp.int32(0)), count, size, n_chunks, add)


def chunk_of(index, k, size: int):
    """Entries of chunk k of an :func:`active_index` (``size`` slots from k size)."""
    return jax.lax.dynamic_slice_in_dim(index, k * size, size)


def chunked(carry, count, size: int, n_chunks: int, compute):
    """carry = compute(carry, k) for the chunks k = 0, 1, ... that hold active entries.

    Two-level scan (groups of chunks) so that skipping costs ~2 sqrt(n_chunks) conds.
    Under vmap the skip tests the batch's largest count (fibrejax.batching.batch_max,
    unbatched, so the conds stay conds); a chunk beyond a member's own count holds none of
    its active entries, and ``compute`` must then leave that member's carry unchanged.
    """
    count = batch_max(count)
    if n_chunks == 1:
        return compute(carry, jnp.int32(0))
    carry = _varying_like(carry, jax.eval_shape(compute, carry, jnp.int32(0)))
    skip = lambda c, _: c
    inner = int(np.ceil(np.sqrt(n_chunks)))
    outer = -(-n_chunks // inner)

    def chunk(c, k):
        return jax.lax.cond(k * size < count, compute, skip, c, k), None

    def group(c, g):
        def run(c_, g_):
            return jax.lax.scan(chunk, c_, g_ * inner + jnp.arange(inner, dtype=jnp.int32))[0]
        return jax.lax.cond(g * (inner * size) < count, run, skip, c, g), None

    return jax.lax.scan(group, carry, jnp.arange(outer, dtype=jnp.int32))[0]


def _vma(a):
    """The mesh axes ``a`` varies over inside shard_map (empty outside)."""
    t = getattr(a, "manual_axis_type", None)
    if t is not None:
        return frozenset(t.varying)
    return frozenset(getattr(jax.typeof(a), "vma", ()))


def _varying_like(carry, out):
    """``carry`` cast to vary over the mesh axes the compute's output ``out`` varies over
    (inside shard_map a skipped chunk must return the same kind of value as a computed
    one; outside it this is the identity)."""
    def cast(c, o):
        need = tuple(sorted(_vma(o) - _vma(c)))
        return jax.lax.pcast(c, need, to="varying") if need else c
    return jax.tree_util.tree_map(cast, carry, out)


def scatter_rows(acc, at, rows):
    """acc.at[at].add(rows) for rows [B, C] into acc [N, C]; indices >= N are dropped."""
    return acc.at[at].add(rows, mode="drop")
