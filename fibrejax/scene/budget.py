"""Memory budget of a scene, estimated from its config before anything is allocated.

A scene too large for the machine is refused with one line naming the keys that
size it (``fibres.n_fibres``, ``domain.size``, ``grid.cells``) and the estimate,
instead of building for minutes and then failing with MemoryError or "array is
too big". The estimate of the peak resident memory (bytes) is the sum

    BASE_BYTES                                       jax, XLA, the compiled steps
    + s N (SPHERE_BYTES + K SLOT_BYTES)              N spheres, K neighbour slots each
    + s G GAS_CELL_BYTES                             G gas cells
    + M C HASH_ENTRY_BYTES                           M neighbour-hash cells of C spheres
    + I INSERT_CELL_BYTES                            I cells of the insertion grid

with s = 1 for float32 and 2 for float64. A slot holds a partner index and the
tangential history (11 numbers); the neighbour hash (cells one cut-off 2 r + skin
wide, the box padded by a cut-off in y) is allocated densely by jax-md when the
list is built, with room for C = 1.5 x (spheres per cell) + K; random insertion
keeps a table of 16 int64 per cell of 1.02 d (``fibrejax.scene.fibres``), made as
``-np.ones`` (two copies at once). The sum is conservative: the insertion and the
hash are freed before the run's largest arrays exist.

The constants were measured once, on the 2-core x86-64 machine this project is
developed on (23 GiB, jax 0.12.1 CPU, float32), by ``benchmarks/memory_figures.py``:
high-water marks (VmHWM, reset between phases) of the build and of a second sweep
chunk of eight quickstart-like scenes (up to 16,000 spheres, 32 slots, 1.5e6 gas
cells, 8.8e7 hash entries), least-squares fitted (the fit is within ~60 MiB of each
peak; a second run gave SPHERE 909, SLOT 408, GAS_CELL 237, HASH_ENTRY 24.8).
INSERT_CELL_BYTES is counted, not fitted. On those scenes the estimate is 0-35 % above
the measured peak. It is meant to refuse scenes many times too large, not to pack
memory to the last byte. The fit predates the compact pair list (fibrejax/dem/pairs.py:
entries sorted by owner, a cell table sized for a packed bed instead of jax-md's dense
hash) and has not been redone since: rerun ``benchmarks/memory_figures.py`` to refit.

The limit is the memory available now (``MemAvailable`` of /proc/meminfo, else
the physical memory); the environment variable ``FIBREJAX_MEMORY_GB`` replaces
it (e.g. to allow swap, or on a machine busy only at the moment of the check).
"""
from __future__ import annotations

import dataclasses
import math
import os

from ..config import Config
from ..errors import ConfigError
from .sizes import grid_shape, sphere_diameter

BASE_BYTES = 9.2e8        # resident after the first chunk: jax, XLA, compiled steps
SPHERE_BYTES = 600.0      # per sphere, besides its neighbour slots (run)
SLOT_BYTES = 430.0        # per neighbour slot of a sphere (run)
GAS_CELL_BYTES = 265.0    # per gas cell (run)
HASH_ENTRY_BYTES = 24.0   # per entry (cell x capacity) of the neighbour hash (build)
INSERT_CELL_BYTES = 2 * 16 * 8 + 8   # per insertion cell: 16 int64, twice, + an int64 count

MIN_SLOTS = 8             # fibrejax.dem.system.MIN_SLOTS: slots per sphere at least
CAPACITY_MULTIPLIER = 1.5  # spare room of the neighbour table and of the hash cells
PACKED_FRACTION = 0.64    # solid fraction of a random close packing: the densest bed
INSERT_GAP = 0.02         # insertion cells are (1 + gap) d wide (fibrejax.scene.fibres)
ENV = "FIBREJAX_MEMORY_GB"


@dataclasses.dataclass(frozen=True)
class Sizes:
    """What a scene allocates, counted from its config."""

    spheres: int
    slots: int            # neighbour slots per sphere
    hash_entries: int     # neighbour-hash cells x spheres per cell
    insert_cells: int     # cells of the random-insertion grid
    gas_cells: int


def scene_sizes(cfg: Config) -> Sizes:
    """Counts of :class:`Sizes` for ``cfg`` (a packed bed's neighbours and cell occupancy)."""
    d = sphere_diameter(cfg)
    cutoff = d * (1.0 + cfg.dem.skin)                       # 2 r + skin (m)
    ball = PACKED_FRACTION * (2.0 * cutoff / d) ** 3        # sphere centres within a cut-off
    slots = max(MIN_SLOTS, math.ceil(CAPACITY_MULTIPLIER * 0.5 * ball))   # partners j > i
    Lx, Ly, Lz = cfg.domain.size
    hash_cells = math.prod(max(1, math.floor(L / cutoff)) for L in (Lx, Ly + 2.0 * cutoff, Lz))
    per_cell = PACKED_FRACTION * cutoff ** 3 / (math.pi / 6.0 * d ** 3)
    capacity = math.ceil(CAPACITY_MULTIPLIER * per_cell) + slots
    H = cfg.domain.insert_height or Ly
    insert_cells = math.prod(max(1, math.floor(L / ((1.0 + INSERT_GAP) * d))) for L in (Lx, H, Lz))
    gas = math.prod(grid_shape(cfg, d)) if cfg.gas.enabled else 0
    return Sizes(spheres=cfg.fibres.n_fibres * cfg.fibres.spheres_per_fibre, slots=slots,
                 hash_entries=(hash_cells + 1) * capacity, insert_cells=insert_cells,
                 gas_cells=gas)


def estimate_terms(cfg: Config, sizes: Sizes) -> dict[str, float]:
    """Estimated peak bytes by the keys that size them (see the module docstring)."""
    s = 2.0 if cfg.fidelity.precision == "float64" else 1.0
    gas_key = "grid.cells" if any(cfg.grid.cells) else "domain.size / grid.cell_size"
    return {
        "fibres.n_fibres": s * sizes.spheres * (SPHERE_BYTES + sizes.slots * SLOT_BYTES),
        "domain.size": sizes.hash_entries * HASH_ENTRY_BYTES
                       + sizes.insert_cells * INSERT_CELL_BYTES,
        gas_key: s * sizes.gas_cells * GAS_CELL_BYTES,
    }


def estimate_bytes(cfg: Config) -> tuple[float, dict[str, float]]:
    """Estimated peak resident memory of the scene (bytes), and its terms by key."""
    terms = estimate_terms(cfg, scene_sizes(cfg))
    return BASE_BYTES + sum(terms.values()), terms


def available_bytes() -> float:
    """The memory limit (bytes): FIBREJAX_MEMORY_GB if set, else the memory available now."""
    given = os.environ.get(ENV)
    if given:
        try:
            gib = float(given)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and gib > 0):
            raise ConfigError(ENV, f"must be a number of GiB > 0, got {given!r}")
        return gib * 2**30
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB"


def check_memory(cfg: Config, members: int = 1) -> None:
    """Refuse a scene whose estimated peak memory exceeds :func:`available_bytes`.

    ``members``: the scene's copies held at once (an ensemble's lanes on this host).
    The message names the estimate, the limit, and the keys by their share.
    """
    total, terms = estimate_bytes(cfg)
    terms = {k: v * members for k, v in terms.items()}
    total = BASE_BYTES + sum(terms.values())
    limit = available_bytes()
    if total <= limit:
        return
    order = sorted(terms, key=terms.get, reverse=True)
    share = ", ".join(f"{k} {_gib(terms[k])}" for k in order if terms[k] > 0)
    copies = f" for {members} ensemble members" if members > 1 else ""
    raise ConfigError(order[0], f"the scene needs about {_gib(total)} of memory{copies} ({share}, "
                      f"{_gib(BASE_BYTES)} base) but {_gib(limit)} are available; make it "
                      f"smaller, or set {ENV} to allow more")
