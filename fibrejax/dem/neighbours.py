"""Neighbour search for sphere contacts: a compact list of candidate pairs from a cell list.

The box is periodic in x and z and bounded by walls in y. Positions are hashed
into cells of a box padded in y by one cut-off on each side (no pair can reach
across the padded y-period), with the minimum image in x and z.

The list (:class:`PairList`) holds every pair i < j of spheres closer than
``2 r + skin``, except bonded neighbours (consecutive elements of one fibre: their
interaction is the bond, eqs 2.1-2.4; other spheres of the same fibre are kept and
do touch), COMPACTLY: entry p of the flat arrays ``owner`` and ``idx`` is the pair
(owner[p], idx[p]); entries are ordered by owner, so sphere i's pairs are the entries
``start[i] .. start[i + 1] - 1``; unused entries hold N. The contact history of a
pair lives in the same entry of the history table, so a step reads and writes
contiguous arrays whose length is the number of pairs, not N times the fullest row.
The arrays have shape [N, K] (K = ``slots``, the mean capacity per sphere) only so
that their size is a multiple of N; entry p is ``a.reshape(-1)[p]``.

When the list is rebuilt, the history of every pair that survives is carried to
the pair's new entry by partner id (:func:`carry_history`). A list that overflows
(more pairs than entries, a sphere with more partners than the build's row
capacity, or a cell with more spheres than the cell capacity) sets its overflow
flag; the host then allocates a larger list and redoes the work (see
:mod:`fibrejax.dem.system`). The host allocation (:func:`allocate`) sizes the
capacities from the positions; the rebuild inside jit (:func:`rebuild`) keeps them.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass, static
from . import vectors as vec


@pytree_dataclass
class NeighbourSpec:
    """Static description of the neighbour search.

    Attributes:
      lengths: domain (Lx, Ly, Lz) (m).
      cutoff: list radius 2 r_s + skin (m).
      skin: extra radius (m); rebuild when any sphere moved more than skin/2.
      n_per_fibre: spheres per fibre (for masking bonded pairs).
      pad: y padding of the hashing box (m).
      capacity_multiplier: headroom of every capacity over what the allocation needed.
      row_block: spheres whose rows a rebuild builds at once (0: all, in one go, with no
        loop: the accelerator's way; on a CPU blocks of ROW_BLOCK stay in cache).
      whole_fibre: drop every pair within one fibre, not only the bonded neighbours
        (rigid fibres: their spheres never touch each other).
    """

    lengths: tuple = static()
    cutoff: float = static()
    skin: float = static()
    n_per_fibre: int = static()
    pad: float = static()
    capacity_multiplier: float = static(default=1.5)
    row_block: int = static(default=1024)
    whole_fibre: bool = static(default=False)


def make_spec(lengths, radius: float, skin: float, n_per_fibre: int,
              capacity_multiplier: float = 1.5, row_block: int = 1024,
              whole_fibre: bool = False) -> NeighbourSpec:
    cutoff = 2.0 * float(radius) + float(skin)
    return NeighbourSpec(lengths=tuple(float(v) for v in lengths), cutoff=cutoff,
                         skin=float(skin), n_per_fibre=int(n_per_fibre),
                         pad=cutoff, capacity_multiplier=capacity_multiplier,
                         row_block=int(row_block), whole_fibre=bool(whole_fibre))


def same_fibre_dropped(i, j, n_per_fibre: int, whole_fibre: bool):
    """True for the pairs (i, j > i) that are not contacts: the bonded neighbour
    j = i + 1 within a fibre of n_per_fibre spheres, or any j of the same fibre when
    ``whole_fibre`` (rigid fibres)."""
    if n_per_fibre <= 1:
        return jnp.zeros(jnp.broadcast_shapes(jnp.shape(i), jnp.shape(j)), bool)
    if whole_fibre:
        return (j // n_per_fibre) == (i // n_per_fibre)
    return (j == i + 1) & ((i % n_per_fibre) != n_per_fibre - 1)


def hash_positions(x_flat, spec: NeighbourSpec):
    """Map unwrapped positions into the padded hashing box [0,Lx) x [0,Ly+2pad) x [0,Lz)."""
    Lx, _, Lz = spec.lengths
    xw = jnp.mod(x_flat[:, 0], Lx)
    zw = jnp.mod(x_flat[:, 2], Lz)
    yw = x_flat[:, 1] + spec.pad
    return jnp.stack([xw, yw, zw], axis=-1)


def cell_grid(spec: NeighbourSpec):
    """Cells per side (3 ints) and cell size (3 floats, m) of the hashing box.

    Cells are at least one cut-off wide. A side shorter than three cut-offs is one
    cell: its spheres are all candidates of each other along that side (no shifted
    neighbour cell, which would be the same cell again).
    """
    Lx, Ly, Lz = spec.lengths
    box = np.array([Lx, Ly + 2.0 * spec.pad, Lz])
    per_side = np.floor(box / spec.cutoff)
    per_side = np.where(per_side >= 3, per_side, 1)
    size = box / per_side
    return tuple(int(c) for c in per_side), tuple(float(v) for v in size)


# --------------------------------------------------------------------------- the list
def _rebuild_fn(*args, **kwargs):
    return rebuild(*args, **kwargs)


@pytree_dataclass
class PairList:
    """The compact list of candidate pairs (module docstring).

    Attributes:
      idx: partner j of each entry, [N, K] int32 (entry p is idx.reshape(-1)[p]); N = unused.
      owner: sphere i < j of each entry, [N, K] int32; N = unused. Entries are sorted by i.
      start: first entry of each sphere's pairs, [N + 1] int32; start[N] = number of pairs.
      overflow: [1] bool: more pairs than entries, a row over ``max_occupancy`` or a cell
        over ``cell_list_capacity`` at the last build (the list is then incomplete).
      cell_list_capacity: spheres a cell may hold (static).
      max_occupancy: partners one sphere may have (static; the build's row width).
    """

    idx: jnp.ndarray
    owner: jnp.ndarray
    start: jnp.ndarray
    overflow: jnp.ndarray
    cell_list_capacity: int = static()
    max_occupancy: int = static()

    @property
    def did_buffer_overflow(self):
        return jnp.any(self.overflow)

    @property
    def capacity(self) -> int:
        """Number of entries (N K)."""
        return int(np.prod(self.idx.shape))

    @property
    def count(self):
        """Number of pairs (traced)."""
        return self.start[-1]

    @property
    def update_fn(self):
        """The in-jit rebuild, :func:`rebuild`(x_flat, pairs, spec)."""
        return _rebuild_fn


def _host_cells(x_flat, spec):
    """Cell of every sphere and the largest cell occupancy (host, numpy)."""
    pos = np.asarray(hash_positions(jnp.asarray(x_flat), spec))
    (cx, cy, cz), size = cell_grid(spec)
    ix = np.mod(np.floor(pos[:, 0] / size[0]).astype(int), cx)
    iy = np.clip(np.floor(pos[:, 1] / size[1]).astype(int), 0, cy - 1)
    iz = np.mod(np.floor(pos[:, 2] / size[2]).astype(int), cz)
    key = (iz * cy + iy) * cx + ix
    return int(np.bincount(key).max()) if len(key) else 0


PACKING = 0.74   # the densest packing of equal spheres (fcc)


def packed_cell_capacity(spec: NeighbourSpec) -> int:
    """Spheres a cell holds in a packed bed, with the list's headroom: multiplier x the
    densest packing's share of the cell volume in spheres, plus 2 for the fluctuation."""
    radius = 0.5 * (spec.cutoff - spec.skin)
    _, size = cell_grid(spec)
    share = PACKING * float(np.prod(size)) / (4.0 / 3.0 * math.pi * radius ** 3)
    return math.ceil(spec.capacity_multiplier * share) + 2


def capacities(x_flat, spec: NeighbourSpec, extra_capacity: int = 0, min_slots: int = 1,
               min_row: int = 1, parts: int = 1):
    """(cell capacity, row capacity, entries per sphere) a list at x_flat needs (host).

    The need times ``spec.capacity_multiplier``: spheres per cell (at least what a
    packed bed needs, :func:`packed_cell_capacity`, so that a bed inserted dilute and
    deposited keeps its cells), partners per sphere (at least ``min_row``) and entries
    per sphere K = max(min_slots, multiplier x pairs / N) + extra_capacity; with
    ``parts`` > 1, of the largest of the lists that split the pairs between ``parts``
    devices (:func:`build`).
    """
    x_flat = jnp.asarray(x_flat)
    N = x_flat.shape[0]
    mult = spec.capacity_multiplier
    cell_cap = min(max(N, 1), max(math.ceil(_host_cells(x_flat, spec) * mult),
                                  packed_cell_capacity(spec)))
    rows = [np.asarray(_partner_counts(x_flat, spec, cell_cap, (p, parts))) for p in range(parts)]
    row_cap = max(int(min_row), max(math.ceil(int(r.max(initial=0)) * mult) for r in rows), 1)
    pairs = max(int(r.sum()) for r in rows)
    slots = max(int(min_slots), math.ceil(mult * pairs / max(N, 1))) + int(extra_capacity)
    return cell_cap, row_cap, max(slots, 1)


def allocate(x_flat, spec: NeighbourSpec, extra_capacity: int = 0, min_slots: int = 1,
             min_row: int = 1) -> PairList:
    """Allocate and build a list at positions x_flat [N, 3] (m), on the host, with the
    :func:`capacities` it needs."""
    caps = capacities(x_flat, spec, extra_capacity, min_slots, min_row)
    return build_on_host(jnp.asarray(x_flat), spec, *caps)


def _partner_counts(x_flat, spec, cell_cap, part):
    """Partners of every sphere, whatever their number (jitted)."""
    fn = lambda x: cell_list_pairs(hash_positions(x, spec), spec, cell_cap, 1, part)[1]
    return jax.jit(fn)(x_flat)


def build(x_flat, spec: NeighbourSpec, cell_capacity: int, row_capacity: int,
          slots: int, part=(0, 1)) -> PairList:
    """A list with the given static capacities, built at x_flat (jit-safe).

    ``part`` = (index, count): only the pairs with (i + j) mod count = index, the share of
    one of ``count`` devices (index may be traced); (0, 1) is every pair.
    """
    pos = hash_positions(x_flat, spec)
    dense, counts, cell_overflow = cell_list_pairs(pos, spec, cell_capacity, row_capacity, part)
    N = x_flat.shape[0]
    owner, idx, start, full = compact(dense, counts, N * slots)
    overflow = (cell_overflow | full | (jnp.max(counts, initial=0) > row_capacity))[None]
    return PairList(idx=idx.reshape(N, slots), owner=owner.reshape(N, slots), start=start,
                    overflow=overflow, cell_list_capacity=int(cell_capacity),
                    max_occupancy=int(row_capacity))


build_on_host = jax.jit(build, static_argnums=(1, 2, 3, 4, 5))   # once per capacity


def rebuild(x_flat, pairs: PairList, spec: NeighbourSpec, part=(0, 1)) -> PairList:
    """Rebuild an allocated list at new positions, keeping its capacities (jit-safe)."""
    return build(x_flat, spec, pairs.cell_list_capacity, pairs.max_occupancy,
                 pairs.idx.shape[1], part)


def compact(dense, counts, capacity: int):
    """Rows of a dense table [N, R] (row i: counts[i] partners, then N) as flat entries.

    Returns (owner [capacity], idx [capacity], start [N + 1], full): the entries of
    row i at start[i] .. start[i] + counts[i] - 1, unused entries N, and whether the
    pairs did not all fit (the list is then cut at ``capacity``).
    """
    N, R = dense.shape
    counts = jnp.minimum(counts, R)
    start = jnp.concatenate([jnp.zeros((1,), jnp.int32), jnp.cumsum(counts, dtype=jnp.int32)])
    col = jnp.arange(R, dtype=jnp.int32)
    at = jnp.where(col[None, :] < counts[:, None], start[:-1, None] + col[None, :], capacity)
    row = jnp.broadcast_to(jnp.arange(N, dtype=jnp.int32)[:, None], (N, R))
    empty = jnp.full((capacity,), N, jnp.int32)
    put = lambda vals: empty.at[at.reshape(-1)].set(vals.reshape(-1), mode="drop",
                                                    unique_indices=True)
    full = start[-1] > capacity
    return put(row), put(dense), jnp.minimum(start, capacity), full


def dense_view(pairs: PairList, width: int):
    """The list as a dense table [N, width]: row i's partners, then N (jit-safe)."""
    N = pairs.idx.shape[0]
    flat = pairs.idx.reshape(-1)
    col = jnp.arange(width, dtype=jnp.int32)
    at = pairs.start[:-1, None] + col[None, :]
    inside = at < pairs.start[1:, None]
    return jnp.where(inside, flat[jnp.minimum(at, flat.shape[0] - 1)], N), at




def cell_list_pairs(pos, spec: NeighbourSpec, capacity: int, slots: int, part=(0, 1)):
    """Dense upper-triangle table [N, slots] from a cell list (jit-safe).

    Spheres are sorted by cell; each cell keeps up to ``capacity`` of them. The
    candidates of sphere i are the spheres of its 27 surrounding cells (periodic in x
    and z; the y padding of the hashing box keeps the walls' sides empty; a side of one
    cell has no neighbour cells along it); partner j is kept if j > i, it is not i's
    bonded neighbour (nor of i's fibre at all with ``spec.whole_fibre``,
    :func:`same_fibre_dropped`) and |x_j - x_i| < cut-off (minimum image in x and z). Row i lists
    its partners in candidate order, padded with N. Rows are built in blocks of
    ``spec.row_block`` spheres (lax.map), or all at once.

    Args:
      pos: positions in the hashing box (:func:`hash_positions`), [N, 3] (m).
      capacity: spheres per cell; slots: partners per row (static).
      part: (index, count): keep only the pairs with (i + j) mod count = index.
    Returns:
      (idx [N, slots] int32, partners of each sphere [N] (all of them, also beyond
      slots), cell overflow flag).
    """
    N = pos.shape[0]
    (cx, cy, cz), size = cell_grid(spec)
    n_cells = cx * cy * cz
    cell = [jnp.floor(pos[:, a] / size[a]).astype(jnp.int32) for a in range(3)]
    ix = jnp.mod(cell[0], cx)
    iy = jnp.clip(cell[1], 0, cy - 1)
    iz = jnp.mod(cell[2], cz)
    key = (iz * cy + iy) * cx + ix
    order = jnp.argsort(key).astype(jnp.int32)
    count = jnp.zeros((n_cells + 1,), jnp.int32).at[key].add(1)   # last cell: always empty
    start = jnp.cumsum(count) - count
    cell_overflow = jnp.max(count) > capacity
    # cell tables [n_cells + 1, capacity]: sphere ids (N = empty) and their coordinates
    t = jnp.arange(capacity, dtype=jnp.int32)
    filled = t[None, :] < count[:, None]
    at = jnp.minimum(start[:, None] + t[None, :], N - 1)
    table_id = jnp.where(filled, order[at], N)
    sorted_pos = pos[order]
    table_x = tuple(sorted_pos[:, a][at] for a in range(3))

    rows = max(1, min(spec.row_block or N, N))
    n_blocks = -(-N // rows)
    pad = n_blocks * rows - N
    # padded rows: sphere id N (no partner passes j > N), any cell
    ids = jnp.concatenate([jnp.arange(N, dtype=jnp.int32), jnp.full((pad,), N, jnp.int32)])
    padded = lambda a: jnp.concatenate([a, jnp.zeros((pad,) + a.shape[1:], a.dtype)])
    blocks = tuple(a.reshape((n_blocks, rows) + a.shape[1:])
                   for a in (ids, padded(ix), padded(iy), padded(iz), padded(pos)))
    tables = (table_id, table_x, (cx, cy, cz), n_cells, N)
    idx, total = jax.lax.map(lambda blk: _block_rows(*blk, tables, spec, slots, part), blocks)
    return idx.reshape(-1, slots)[:N], total.reshape(-1)[:N], cell_overflow


def _block_rows(i, ix, iy, iz, pos, tables, spec: NeighbourSpec, slots: int, part=(0, 1)):
    """Rows of the neighbour table for one block of spheres (see cell_list_pairs).

    Returns (idx [rows, slots], number of partners per row [rows]).
    """
    table_id, table_x, (cx, cy, cz), n_cells, N = tables
    R = i.shape[0]
    # the cells around each sphere's cell (27, fewer along sides of one cell)
    steps = [(-1, 0, 1) if c > 1 else (0,) for c in (cx, cy, cz)]
    shifts = np.array([(a, b, c) for c in steps[2] for b in steps[1] for a in steps[0]],
                      np.int32)
    G = len(shifts)
    nx = jnp.mod(ix[:, None] + shifts[None, :, 0], cx)
    ny = iy[:, None] + shifts[None, :, 1]
    nz = jnp.mod(iz[:, None] + shifts[None, :, 2], cz)
    ncell = jnp.where((ny >= 0) & (ny < cy), (nz * cy + ny) * cx + nx, n_cells)  # [R, G]
    cand = table_id[ncell]                                                        # [R, G, C]
    d2 = jnp.zeros(cand.shape, pos.dtype)
    for a in range(3):
        da = table_x[a][ncell] - pos[:, a][:, None, None]
        if a != 1:
            L = spec.lengths[a]
            da = da - L * jnp.round(da / L)
        d2 = d2 + da * da
    ii = i[:, None, None]
    n = spec.n_per_fibre
    keep = (cand < N) & (cand > ii) & (d2 < spec.cutoff ** 2)
    if n > 1:
        keep = keep & ~same_fibre_dropped(ii, cand, n, spec.whole_fibre)
    index, count = part
    if count > 1:
        keep = keep & ((cand + ii) % count == index)
    # Compaction into the row's slots: running counts of kept candidates within each cell
    # and across the cells, summed slice by slice (XLA's cumsum along a short axis is a
    # slow reduce-window on CPU; the masks are materialised first so that they are not
    # recomputed for every later slice). Slot k of row i holds the (k+1)-th kept
    # candidate: its cell g is where the running count across cells first exceeds k,
    # its column where the running count within g does.
    C = cand.shape[2]
    keep = jax.lax.optimization_barrier(keep.astype(jnp.int32))
    acc = keep[:, :, 0]
    within = [acc]
    for c in range(1, C):
        acc = acc + keep[:, :, c]
        within.append(acc)
    within = jnp.stack(within, axis=2)                                             # inclusive
    per_cell = jax.lax.optimization_barrier(acc)
    acc = jnp.zeros((R,), jnp.int32)
    before = []
    for c in range(G):
        before.append(acc)
        acc = acc + per_cell[:, c]
    before = jnp.stack(before, axis=1)                                             # exclusive
    total = acc
    k = jnp.arange(slots, dtype=jnp.int32)
    g = jnp.sum((before + per_cell)[:, None, :] <= k[None, :, None], axis=2, dtype=jnp.int32)
    g = jnp.minimum(g, G - 1)                                                       # [R, slots]
    rank = k[None, :] - jnp.take_along_axis(before, g, axis=1)
    w = jnp.take_along_axis(within, g[:, :, None], axis=1)                          # [R, slots, C]
    col = jnp.minimum(jnp.sum(w <= rank[:, :, None], axis=2, dtype=jnp.int32), C - 1)
    idx = jnp.take_along_axis(cand.reshape(R, -1), g * C + col, axis=1)
    return jnp.where(k[None, :] < total[:, None], idx, N), total


def needs_rebuild(x_flat, x_ref, spec: NeighbourSpec):
    """True when some sphere moved more than skin/2 since the last build."""
    d = [x_flat[:, a] - x_ref[:, a] for a in range(3)]
    # stored before the reduction: XLA:CPU reduces strided inputs slowly
    d2 = vec.materialize(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return jnp.max(d2) > (0.5 * spec.skin) ** 2


def carry_history(old: PairList, old_hist, new: PairList, empty):
    """Move per-entry contact history from an old list to a new one.

    For each new entry (i, j), the history of the old entry of the same pair is
    copied; pairs that are new get ``empty``. Works for lists of different capacity
    (regrowth). ``old_hist`` and ``empty`` are pytrees whose leaves have leading shape
    [N, K_old] and [N, K_new] (entries flat, as the lists').
    """
    if old.capacity == 0 or new.capacity == 0:
        return empty
    return move_history(old_hist, *history_sources(old, new), empty)


def history_sources(old: PairList, new: PairList):
    """(src, found) [N, K_new]: the old entry (flat index) of each new entry's pair, and
    whether it had one.

    Integers and flags only (the part of :func:`carry_history` that reads the lists).
    """
    N, K_new = new.idx.shape
    if old.capacity == 0 or new.capacity == 0:
        return jnp.zeros((N, K_new), jnp.int32), jnp.zeros((N, K_new), bool)
    R_old, R_new = old.max_occupancy, new.max_occupancy
    old_rows, old_at = dense_view(old, R_old)                  # [N, R_old]: partner, entry
    new_rows, _ = dense_view(new, R_new)
    match = (new_rows[:, :, None] == old_rows[:, None, :]) & (new_rows[:, :, None] < N)
    found = jnp.any(match, axis=-1)
    src = jnp.take_along_axis(old_at, jnp.argmax(match, axis=-1), axis=1)   # [N, R_new]
    # the new entry p is (i, t) of the dense view: i = owner[p], t = p - start[i]
    owner = new.owner.reshape(-1)
    i = jnp.minimum(owner, N - 1)
    t = jnp.clip(jnp.arange(owner.shape[0], dtype=jnp.int32) - new.start[i], 0, R_new - 1)
    live = (owner < N) & found[i, t]
    q = jnp.where(live, src[i, t], 0).astype(jnp.int32)
    return q.reshape(N, K_new), live.reshape(N, K_new)


def move_history(old_hist, src, found, empty):
    """The history of the new entries: old entry ``src`` (flat index) where ``found``, else
    ``empty`` (leaves of leading shape [N, K_new])."""
    q, live = src.reshape(-1), found.reshape(-1)

    def take(old_leaf, empty_leaf):
        flat = old_leaf.reshape((-1,) + old_leaf.shape[2:])
        got = flat[q].reshape(empty_leaf.shape)
        f = live.reshape(empty_leaf.shape[:2] + (1,) * (empty_leaf.ndim - 2))
        return jnp.where(f, got, empty_leaf)

    return jax.tree_util.tree_map(take, old_hist, empty)
