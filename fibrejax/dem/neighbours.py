"""Neighbour search for sphere contacts: jax-md cell lists in a periodic-x,z slab.

The box is periodic in x and z and bounded by walls in y. jax-md's cell list
hashes positions into cells of a periodic box, so the list is built in a box
padded in y by one cut-off on each side (no pair can reach across the padded
y-period) with a displacement of our own: minimum image in x and z, plain
difference in y.

Storage is jax-md's Dense format restricted to the upper triangle: row i holds
the partners j > i within ``2 r + skin`` (index N marks an empty slot), so each
pair appears once and its tangential history lives in slot [i, k]. Bonded
neighbours (consecutive elements of one fibre) are masked out here, because
their interaction is the bond (eqs 2.1-2.4), not a contact; other spheres of the
same fibre are kept and do touch.

When the list is rebuilt, the history of every pair that survives is carried
to the pair's new slot by partner id (:func:`carry_history`). A fixed-capacity
list that overflows sets jax-md's overflow bit; the host then reallocates a
larger list and redoes the work (see :mod:`fibrejax.dem.system`).

jax-md allocates the list (on the host: it sizes the table and the cell list);
the rebuilds inside jit are done here (:func:`cell_list_pairs`): the same pairs and
overflow bits as jax-md's update, several times faster on CPU (sorted cell tables,
27-cell candidates built in blocks of rows that stay in cache, running counts by
plain sums instead of XLA's slow short-axis cumsum, no scatter).
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition

from .._pytree import pytree_dataclass, static


def slab_displacement(lengths):
    """Displacement R_a - R_b: minimum image in x and z, free in y (m)."""
    Lx, _, Lz = (float(v) for v in lengths)
    period = jnp.array([Lx, 0.0, Lz])
    has_period = jnp.array([1.0, 0.0, 1.0])

    def displacement(Ra, Rb, **unused):
        dR = Ra - Rb
        safe = jnp.where(has_period > 0, period, 1.0)
        return dR - has_period * safe * jnp.round(dR / safe)

    return displacement


def minimum_image(dR, lengths):
    """Apply the x/z minimum-image convention to displacement vectors [..., 3]."""
    Lx, _, Lz = (float(v) for v in lengths)
    return dR.at[..., 0].add(-Lx * jnp.round(dR[..., 0] / Lx)).at[..., 2].add(
        -Lz * jnp.round(dR[..., 2] / Lz))


@pytree_dataclass
class NeighbourSpec:
    """Static description of the neighbour search.

    Attributes:
      lengths: domain (Lx, Ly, Lz) (m).
      cutoff: list radius 2 r_s + skin (m).
      skin: extra radius (m); rebuild when any sphere moved more than skin/2.
      n_per_fibre: spheres per fibre (for masking bonded pairs).
      pad: y padding of the hashing box (m).
      whole_fibre: drop every pair within one fibre, not only the bonded neighbours
        (rigid fibres: their spheres never touch each other).
    """

    lengths: tuple = static()
    cutoff: float = static()
    skin: float = static()
    n_per_fibre: int = static()
    pad: float = static()
    capacity_multiplier: float = static(default=1.5)
    whole_fibre: bool = static(default=False)

    @property
    def hash_box(self):
        Lx, Ly, Lz = self.lengths
        return jnp.array([Lx, Ly + 2.0 * self.pad, Lz], dtype=jnp.float32)


def make_spec(lengths, radius: float, skin: float, n_per_fibre: int,
              capacity_multiplier: float = 1.5, whole_fibre: bool = False) -> NeighbourSpec:
    cutoff = 2.0 * float(radius) + float(skin)
    return NeighbourSpec(lengths=tuple(float(v) for v in lengths), cutoff=cutoff,
                         skin=float(skin), n_per_fibre=int(n_per_fibre),
                         pad=cutoff, capacity_multiplier=capacity_multiplier,
                         whole_fibre=bool(whole_fibre))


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


def _upper_unbonded_mask(n_per_fibre: int, whole_fibre: bool = False):
    """jax-md custom mask: keep j > i and drop the pairs of :func:`same_fibre_dropped`."""

    def mask(idx):
        N = idx.shape[0]
        i = jnp.arange(N, dtype=idx.dtype)[:, None]
        drop = (idx <= i) | same_fibre_dropped(i, idx, n_per_fibre, whole_fibre)
        return jnp.where(drop, N, idx)

    return mask


@functools.lru_cache(maxsize=64)
def neighbour_fns(spec: NeighbourSpec):
    """jax-md neighbour-list functions for this spec (always rebuild when called).

    One set per spec (cached): the lists it allocates carry these functions as static
    metadata, so scenes of one spec share their compiled programs (a sweep's members,
    repeated runs in one process).
    """
    disp = slab_displacement(spec.lengths)
    box = spec.hash_box
    use_cells = bool(jnp.all(spec.cutoff < box / 3.0))
    return partition.neighbor_list(
        disp, box, r_cutoff=spec.cutoff, dr_threshold=0.0,
        capacity_multiplier=spec.capacity_multiplier,
        disable_cell_list=not use_cells, mask_self=True,
        custom_mask_function=_upper_unbonded_mask(spec.n_per_fibre, spec.whole_fibre),
        format=partition.Dense)


_CELL_LIST_FNS: dict = {}


def allocate(x_flat, spec: NeighbourSpec, extra_capacity: int = 0):
    """Allocate a neighbour list on the host (shapes depend on the data).

    Lists of one spec carry the same functions as static metadata (jax-md makes a new
    cell-list function at every allocation; the rebuilds here never call it, see
    :func:`rebuild`), so equal-sized lists share their compiled programs.
    """
    fns = neighbour_fns(spec)
    nbrs = fns.allocate(hash_positions(x_flat, spec), extra_capacity=extra_capacity)
    if nbrs.cell_list_fn is not None:
        nbrs = dataclasses.replace(
            nbrs, cell_list_fn=_CELL_LIST_FNS.setdefault(spec, nbrs.cell_list_fn))
    return nbrs


def rebuild(x_flat, nbrs, spec: NeighbourSpec):
    """Rebuild an allocated list at new positions (jit-safe, fixed capacity).

    Same pair set and overflow semantics as jax-md's update (pairs j > i within the
    cut-off, bonded neighbours dropped; the overflow bit is set when a cell holds more
    spheres than the cell capacity or a row more partners than its slots), built by
    :func:`cell_list_pairs`. A list allocated without cells (a box under three cut-offs
    wide) is rebuilt by jax-md (all pairs).
    """
    if nbrs.cell_list_capacity is None or nbrs.idx.shape[1] == 0:
        return nbrs.update(hash_positions(x_flat, spec))
    pos = hash_positions(x_flat, spec)
    idx, cell_overflow, row_overflow = cell_list_pairs(
        pos, spec, int(nbrs.cell_list_capacity), int(nbrs.idx.shape[1]))
    error = nbrs.error.update(partition.PEC.CELL_LIST_OVERFLOW, cell_overflow)
    error = error.update(partition.PEC.NEIGHBOR_LIST_OVERFLOW, row_overflow)
    return dataclasses.replace(nbrs, idx=idx, reference_position=pos, error=error)


def cell_grid(spec: NeighbourSpec):
    """Cells per side (3 ints) and cell size (3 floats, m) of the hashing box: cells at
    least one cut-off wide, with jax-md's float32 arithmetic, so that the cells and
    the cell capacity jax-md allocated for them agree."""
    Lx, Ly, Lz = spec.lengths
    box = np.array([Lx, Ly + 2.0 * spec.pad, Lz], np.float32)
    per_side = np.floor(box / np.float32(spec.cutoff))
    size = box / per_side
    return tuple(int(c) for c in per_side), tuple(float(v) for v in size)


ROW_BLOCK = 1024  # spheres per block of rows (the candidates of a block stay in cache)


def cell_list_pairs(pos, spec: NeighbourSpec, capacity: int, slots: int):
    """Upper-triangle neighbour table [N, slots] from a cell list (jit-safe).

    Spheres are sorted by cell; each cell keeps up to ``capacity`` of them. The
    candidates of sphere i are the spheres of its 27 surrounding cells (periodic in x
    and z; the y padding of the hashing box keeps the walls' sides empty); partner j
    is kept if j > i, it is not i's bonded neighbour and |x_j - x_i| < cut-off
    (minimum image in x and z). Row i lists its partners in candidate order, padded
    with N. Rows are built in blocks of ROW_BLOCK spheres (lax.map).

    Args:
      pos: positions in the hashing box (:func:`hash_positions`), [N, 3] (m).
      capacity: spheres per cell; slots: partners per row (static).
    Returns:
      (idx [N, slots] int32, cell overflow flag, row overflow flag).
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

    rows = min(ROW_BLOCK, N)
    n_blocks = -(-N // rows)
    pad = n_blocks * rows - N
    # padded rows: sphere id N (no partner passes j > N), any cell
    ids = jnp.concatenate([jnp.arange(N, dtype=jnp.int32), jnp.full((pad,), N, jnp.int32)])
    padded = lambda a: jnp.concatenate([a, jnp.zeros((pad,) + a.shape[1:], a.dtype)])
    blocks = tuple(a.reshape((n_blocks, rows) + a.shape[1:])
                   for a in (ids, padded(ix), padded(iy), padded(iz), padded(pos)))
    tables = (table_id, table_x, (cx, cy, cz), n_cells, N)
    idx, total = jax.lax.map(lambda blk: _block_rows(*blk, tables, spec, slots), blocks)
    idx = idx.reshape(-1, slots)[:N]
    return idx, cell_overflow, jnp.max(total) > slots


def _block_rows(i, ix, iy, iz, pos, tables, spec: NeighbourSpec, slots: int):
    """Rows of the neighbour table for one block of spheres (see cell_list_pairs).

    Returns (idx [rows, slots], number of partners per row [rows]).
    """
    table_id, table_x, (cx, cy, cz), n_cells, N = tables
    R = i.shape[0]
    # the 27 cells around each sphere's cell
    shifts = np.array([(a, b, c) for c in (-1, 0, 1) for b in (-1, 0, 1) for a in (-1, 0, 1)],
                      np.int32)
    nx = jnp.mod(ix[:, None] + shifts[None, :, 0], cx)
    ny = iy[:, None] + shifts[None, :, 1]
    nz = jnp.mod(iz[:, None] + shifts[None, :, 2], cz)
    ncell = jnp.where((ny >= 0) & (ny < cy), (nz * cy + ny) * cx + nx, n_cells)  # [R, 27]
    cand = table_id[ncell]                                                        # [R, 27, C]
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
    # Compaction into the row's slots: running counts of kept candidates within each cell
    # and across the 27 cells, summed slice by slice (XLA's cumsum along a short axis is a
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
    for c in range(27):
        before.append(acc)
        acc = acc + per_cell[:, c]
    before = jnp.stack(before, axis=1)                                             # exclusive
    total = acc
    k = jnp.arange(slots, dtype=jnp.int32)
    g = jnp.sum((before + per_cell)[:, None, :] <= k[None, :, None], axis=2, dtype=jnp.int32)
    g = jnp.minimum(g, 26)                                                          # [R, slots]
    rank = k[None, :] - jnp.take_along_axis(before, g, axis=1)
    w = jnp.take_along_axis(within, g[:, :, None], axis=1)                          # [R, slots, C]
    col = jnp.minimum(jnp.sum(w <= rank[:, :, None], axis=2, dtype=jnp.int32), C - 1)
    idx = jnp.take_along_axis(cand.reshape(R, -1), g * C + col, axis=1)
    return jnp.where(k[None, :] < total[:, None], idx, N), total


def needs_rebuild(x_flat, x_ref, spec: NeighbourSpec):
    """True when some sphere moved more than skin/2 since the last build."""
    d2 = jnp.sum((x_flat - x_ref) ** 2, axis=-1)
    return jnp.max(d2) > (0.5 * spec.skin) ** 2


def carry_history(old_idx, old_hist, new_idx, empty):
    """Move per-slot contact history from an old neighbour table to a new one.

    For each new slot (i, k) with partner j, the history of the old slot (i, k')
    whose partner is also j is copied; pairs that are new get ``empty``. Works for
    tables of different capacity (regrowth). ``old_hist`` and ``empty`` are pytrees
    whose leaves have leading shape [N, K_old] and [N, K_new].
    """
    if old_idx.shape[1] == 0 or new_idx.shape[1] == 0:
        return empty
    return move_history(old_hist, *history_sources(old_idx, new_idx), empty)


def history_sources(old_idx, new_idx):
    """(src, found) [N, K_new]: the old slot of each new slot's pair, and whether it had one.

    Integers and flags only (the part of :func:`carry_history` that reads the tables).
    """
    N = old_idx.shape[0]
    if old_idx.shape[1] == 0 or new_idx.shape[1] == 0:
        return jnp.zeros(new_idx.shape, jnp.int32), jnp.zeros(new_idx.shape, bool)
    match = (new_idx[:, :, None] == old_idx[:, None, :]) & (new_idx[:, :, None] < N)
    return jnp.argmax(match, axis=-1).astype(jnp.int32), jnp.any(match, axis=-1)


def move_history(old_hist, src, found, empty):
    """The history of the new slots: old slot ``src`` where ``found``, else ``empty``."""
    def take(old_leaf, empty_leaf):
        gathered = jnp.take_along_axis(
            old_leaf, src.reshape(src.shape + (1,) * (old_leaf.ndim - 2)), axis=1)
        f = found.reshape(found.shape + (1,) * (old_leaf.ndim - 2))
        return jnp.where(f, gathered, empty_leaf)

    return jax.tree_util.tree_map(take, old_hist, empty)
