"""The DEM system: state pytree, force assembly, one step, host helpers for long runs.

Data flow of one step (all inside jit, nothing talks to the host):

    positions -> (rebuild the pair list if a sphere moved > skin/2, carrying
    contact history by partner id; neighbours.py) -> sphere-sphere contacts
    (pairs.py, the law of contact.py) + sphere-wall contacts (walls.py) + bonds
    (bonds.py) + gravity + external (gas) force -> leapfrog update (integrate.py)

The step is composed at trace time from what the scene needs: no bonds for
AR = 1, no walls for a wall-free box, no external force for a dry run. The
contact passes evaluate the active entries only on a CPU and every entry at once,
with no loop or conditional, on an accelerator (``DEMSystem.evaluate``,
:mod:`fibrejax.dem.active`).
:func:`step_with_aux` also reports the forces of the spheres on the two walls
(:class:`StepAux`); :func:`step` drops them. The contact history is the record
the model's tangential contact model declares (:mod:`fibrejax.dem.tangential`).
Long runs are the runner's (:mod:`fibrejax.runner`: compiled chunks of steps,
a host loop that regrows an overflowed neighbour table with :func:`regrow` and
checks states with :func:`check_finite`).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass, static
from ..batching import member_cond, select, shared_cond
from ..errors import SimulationError
from .params import DEMModel, DEMParams
from . import active as act
from . import bonds as bonds_mod
from . import multidevice
from . import neighbours as nb
from . import rigid as rigid_mod
from . import walls as walls_mod
from .contact import with_laws
from .pairs import pair_contact_forces
from .tangential import empty_history
from .integrate import (Spheres, kinetic_energy, leapfrog_update, potential_energy,
                        split_positions)

# Pair-list entries per sphere at allocation, at least: room for a bed inserted dilute to
# settle, or a settled one to compact, without a regrowth (each regrowth recompiles the
# step). A settled bed of the case-10 fibres has 1.6 pairs within 2 r + 0.2 d per sphere,
# a deposited bed of plain spheres ~4 (a table of 4 regrew to 6 there).
MIN_SLOTS = 6
MIN_ROW = 16   # partners one sphere may have, at least (a dense packing reaches ~12)
ROW_BLOCK = 1024   # rows of the pair list a CPU rebuild builds at once (they stay in cache)


@pytree_dataclass
class DEMState:
    """Everything that evolves in a DEM run.

    Attributes:
      spheres: positions (unwrapped: fibres stay contiguous across periodic
        boundaries), half-step velocities and angular velocities, [F, n, 3].
      bonds: accumulated bond forces and moments (bonds.py), [F, n-1, ...].
      contacts: tangential history per entry of the pair list, leading shape [N, K]
        (entries flat, as the list's; the History record of the model's tangential
        contact model).
      walls: tangential history per sphere and wall (bottom, top), [N, 2].
      nbrs: the pair list (:class:`fibrejax.dem.neighbours.PairList`: pairs i < j within
        2 r + skin, bonded pairs excluded).
      x_ref: flat positions at the last neighbour build, [N, 3] (m).
      time: simulated time (s).
      n_rebuilds: number of neighbour-list rebuilds so far.
      bodies: the rigid bodies of a rigid-fibre model (:class:`rigid.RigidBodies`),
        whose spheres ``spheres`` follows; None for bonded fibres and spheres.
    """

    spheres: Spheres
    bonds: Any
    contacts: Any
    walls: Any
    nbrs: Any
    x_ref: jnp.ndarray
    time: jnp.ndarray
    n_rebuilds: jnp.ndarray
    bodies: Any = None


@pytree_dataclass
class DEMSystem:
    """Static pieces of a DEM scene: the model, the neighbour spec, how contacts are evaluated.

    ``evaluate``: "auto" (default: "active" on a CPU, "all" on an accelerator), "active"
    (the law only on the entries in contact, skipping the rest with conditionals) or
    "all" (every entry, no loop or conditional); see :mod:`fibrejax.dem.active`.
    ``devices``: the number of devices the work of a step is split over
    (:mod:`fibrejax.dem.multidevice`; 1 = one device, the default).
    """

    model: DEMModel = static()
    spec: nb.NeighbourSpec = static()
    evaluate: str = static(default="auto")
    devices: int = static(default=1)


def make_system(model: DEMModel, params: DEMParams, skin: float | None = None,
                capacity_multiplier: float = 1.5, evaluate: str = "auto",
                devices: int = 1) -> DEMSystem:
    """Static system for ``model`` with the spheres of ``params`` (on the host).

    The system's model holds its contact laws as the registered classes
    (:func:`fibrejax.dem.contact.with_laws`: an unknown name is refused here, once). The
    neighbour spec is sized by the sphere radius ``float(params.radius)`` (m), which must be
    concrete. ``skin`` (m) defaults to model.skin, or 0.2 sphere
    diameters if that is 0. ``evaluate``, ``devices``: see :class:`DEMSystem`.
    """
    act.resolve(evaluate)          # validates the name
    model = with_laws(model)
    if isinstance(devices, bool) or not isinstance(devices, int) or devices < 1:
        raise ValueError(f"devices must be an integer >= 1, got {devices!r}")
    if model.n_fibres % devices:
        raise ValueError(f"{model.n_fibres} fibres cannot be split evenly over {devices} "
                         "devices")
    if devices > 1:
        multidevice.mesh(devices)  # checks that JAX has them
    try:
        radius = float(params.radius)
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise ValueError("make_system needs a concrete params.radius (a host value, not a "
                         "tracer or a batch)") from None
    if skin is None:
        skin = model.skin if model.skin > 0 else 0.4 * float(radius)
    # the accelerator path builds all rows of a rebuild at once (no loop)
    row_block = ROW_BLOCK if act.resolve(evaluate) == "active" else 0
    spec = nb.make_spec(model.domain.lengths, float(radius), float(skin),
                        model.n_per_fibre, capacity_multiplier, row_block,
                        whole_fibre=model.rigid)
    return DEMSystem(model=model, spec=spec, evaluate=evaluate, devices=devices)


def init_state(system: DEMSystem, x, v=None, w=None, extra_capacity: int = 0,
               min_slots: int = MIN_SLOTS, params: DEMParams | None = None,
               compensated: bool | None = None) -> DEMState:
    """Initial state from positions x [F, n, 3] (m), on the host (allocates the list).

    The pair list gets K = max(min_slots, 1.5 x current pairs per sphere) +
    extra_capacity entries per sphere (and room for 1.5 x the most partners any
    sphere has, at least MIN_ROW); it is regrown automatically when a run overflows it.
    A rigid-fibre model makes each fibre a rigid body of its spheres
    (:func:`rigid.bodies_from_spheres`); sphere velocities v, w then need ``params``
    (the sphere mass and inertia weigh them into the body's angular momentum).

    ``compensated`` (default: whenever the precision is float32 and the fibres are not
    rigid) stores the positions as float32 pairs x + x_lo
    (:mod:`fibrejax.dem.integrate`), x_lo taken from the given positions' own
    precision, so that contacts are resolved to float64's precision, not to the float32
    spacing of the absolute position (7.5e-9 m at 0.12 m).
    """
    dtype = jnp.result_type(float)
    if compensated is None:
        compensated = dtype == jnp.float32 and not system.model.rigid
    if compensated and system.model.rigid:
        raise ValueError("compensated positions are for bonded fibres and spheres; a rigid "
                         "fibre's spheres follow its body (compensated=False)")
    x_lo = None
    if compensated and dtype == jnp.float32:
        hi, lo = split_positions(x)
        x, x_lo = jnp.asarray(hi), jnp.asarray(lo)
    elif compensated:
        x_lo = jnp.zeros(np.shape(x), dtype)
    x = jnp.asarray(x, dtype=dtype)
    F, n, _ = x.shape
    v = jnp.zeros_like(x) if v is None else jnp.asarray(v, x.dtype)
    w = jnp.zeros_like(x) if w is None else jnp.asarray(w, x.dtype)
    bodies = None
    if system.model.rigid:
        moving = bool(jnp.any(v != 0) | jnp.any(w != 0))
        if moving and params is None:
            raise ValueError("init_state of rigid fibres with sphere velocities needs params "
                             "(sphere mass and inertia)")
        m, J = (1.0, 0.4) if params is None else (float(params.sphere_mass),
                                                   float(params.sphere_inertia))
        bodies = rigid_mod.bodies_from_spheres(x, v, w, m, J)
        bodies = jax.tree_util.tree_map(lambda a: jnp.asarray(a, x.dtype), bodies)
        if moving:
            sph = rigid_mod.sphere_kinematics(bodies, m, J)
            v, w = sph.v, sph.w
    x_flat = x.reshape(-1, 3)
    caps = nb.capacities(x_flat, system.spec, extra_capacity, min_slots, MIN_ROW,
                         system.devices)
    nbrs = _build_lists(x_flat, system, caps)
    N = F * n
    state = DEMState(
        spheres=Spheres(x=x, v=v, w=w, x_lo=x_lo),
        bonds=bonds_mod.init_bonds(F, n, dtype=x.dtype),
        contacts=empty_history(system.model.tangential, nbrs.idx.shape, dtype=x.dtype),
        walls=walls_mod.empty_wall_history(N, system.model.tangential, dtype=x.dtype),
        nbrs=nbrs, x_ref=x_flat, time=jnp.zeros((), x.dtype),
        n_rebuilds=jnp.zeros((), jnp.int32), bodies=bodies)
    return multidevice.place(state, system.devices) if system.devices > 1 else state


def at_rest(state: DEMState) -> DEMState:
    """The state with every sphere (and rigid body) at rest: velocities zeroed."""
    sph = state.spheres
    state = state.replace(spheres=sph.replace(v=jnp.zeros_like(sph.v), w=jnp.zeros_like(sph.w)))
    if state.bodies is not None:
        b = state.bodies
        state = state.replace(bodies=b.replace(v=jnp.zeros_like(b.v), L=jnp.zeros_like(b.L)))
    return state


def _build_lists(x_flat, system, caps):
    """The pair list(s) of the system at x_flat with capacities caps (host): one list, or one
    per device stacked along the first axis (:mod:`fibrejax.dem.multidevice`)."""
    D = system.devices
    lists = [nb.build_on_host(x_flat, system.spec, *caps, (d, D)) for d in range(D)]
    if D == 1:
        return lists[0]
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *lists)


# --------------------------------------------------------------------------- forces
def fibre_mass(params: DEMParams, n_per_fibre: int):
    """m_f = n m_s (kg): every fibre of a scene has the same n identical spheres."""
    return n_per_fibre * params.sphere_mass


@pytree_dataclass
class StepAux:
    """What a DEM step reports besides the new state (:func:`step_with_aux`).

    Attributes:
      bottom_wall_force: total force the spheres exert on the bottom wall y = 0, (3,) (N).
      top_wall_force: total force the spheres exert on the top wall y = Ly, (3,) (N);
        zero without a top wall.
    Both are contact forces at the positions x_n of the step (leapfrog), zero when the
    model has no walls.
    """

    bottom_wall_force: jnp.ndarray
    top_wall_force: jnp.ndarray

    @staticmethod
    def zeros(dtype) -> "StepAux":
        return StepAux(bottom_wall_force=jnp.zeros(3, dtype), top_wall_force=jnp.zeros(3, dtype))


def total_forces(state: DEMState, system: DEMSystem, params: DEMParams, dt, f_ext=None):
    """Force and torque on every sphere and the updated histories.

    Sum of contacts, walls, bonds, gravity m_s g and an optional external force
    f_ext [F, n, 3] (N) such as the gas force of eq 2.13 (eqs 2.5-2.6). Returns
    (force, torque, contacts, walls, bonds, wall_load): force (N) and torque (N m) as
    [N, 3] arrays (spheres flat), wall_load [2, 3] (N) the force of the
    spheres on the bottom and on the top wall. On several devices (inside
    :func:`fibrejax.dem.multidevice.split_step`) each computes its share and the
    shares are summed.
    """
    model = system.model
    D = system.devices
    sph = state.spheres
    F, n, _ = sph.x.shape
    x, v, w = (a.reshape(-1, 3) for a in (sph.x, sph.v, sph.w))
    x_lo = None if sph.x_lo is None else sph.x_lo.reshape(-1, 3)
    with jax.named_scope("pairs"):
        acc, contacts = pair_contact_forces(x, v, w, state.nbrs, state.contacts, params, model,
                                            dt, system.evaluate, x_lo=x_lo)
    # walls and bonds of this device's block of spheres and fibres (all of them on one)
    d = multidevice.part_index() if D > 1 else 0
    block = lambda a, size: jax.lax.dynamic_slice_in_dim(a, d * size, size)

    def add_block(acc, rows):
        at = d * rows.shape[0]
        return jax.lax.dynamic_update_slice_in_dim(acc, block(acc, rows.shape[0]) + rows, at, 0)

    walls = state.walls
    wall_load = jnp.zeros((2, 3), x.dtype)
    if model.walls:
        with jax.named_scope("walls"):
            N_b = x.shape[0] // D
            rows, walls, wall_load = walls_mod.wall_contact_forces(
                block(x, N_b), block(v, N_b), block(w, N_b), state.walls, params, model, dt,
                system.evaluate, x_lo=None if x_lo is None else block(x_lo, N_b))
            acc = add_block(acc, rows)
    bonds = state.bonds
    if model.has_bonds:
        with jax.named_scope("bonds"):
            rows, bonds = bonds_mod.bond_force_rows(
                *(block(a, F // D) for a in (sph.x, sph.v, sph.w)), state.bonds, params, dt)
            acc = add_block(acc, rows)
    if D > 1:
        acc, wall_load = multidevice.total((acc, wall_load))
    force = acc[:, :3] + params.sphere_mass * params.gravity
    if f_ext is not None:
        force = force + jnp.reshape(f_ext, (-1, 3))
    return force, acc[:, 3:], contacts, walls, bonds, wall_load


def _empty_table(hist, shape):
    """An all-zero record with the structure of ``hist`` (any History) and leading ``shape``."""
    return jax.tree_util.tree_map(lambda a: jnp.zeros(tuple(shape) + a.shape[2:], a.dtype), hist)


def _part(system: DEMSystem):
    """(index, count) of this device's share of the pairs."""
    D = system.devices
    return (multidevice.part_index(), D) if D > 1 else (0, 1)


def rebuild(state: DEMState, system: DEMSystem) -> DEMState:
    """The state with its pair list rebuilt at the current positions, history carried."""
    x_flat = state.spheres.x.reshape(-1, 3)
    nbrs = nb.rebuild(x_flat, state.nbrs, system.spec, _part(system))
    empty = _empty_table(state.contacts, nbrs.idx.shape)
    hist = nb.carry_history(state.nbrs, state.contacts, nbrs, empty)
    return state.replace(nbrs=nbrs, contacts=hist, x_ref=x_flat, n_rebuilds=state.n_rebuilds + 1)


def maybe_rebuild(state: DEMState, system: DEMSystem) -> DEMState:
    """Rebuild the pair list if a sphere moved more than skin/2 since the last build.

    In two conds: the new list (integers: pairs, starts, overflow flag, the old entry of
    each new pair) and then the state moved onto it. Under vmap (an ensemble) each member
    builds its own list only when it needs one (fibrejax.batching.member_cond), and the
    cheap move runs once for the batch, each member keeping its own choice
    (fibrejax.batching.shared_cond). On the accelerator path (``evaluate="all"``) neither
    is a conditional: the list is rebuilt at every step and kept only where it is needed
    (fibrejax.batching.select), so the step has no conditional at all: a conditional
    costs a device-host round trip per step there (what the rebuild at every step costs on
    a GPU instead is not measured: no GPU was at hand).
    """
    x_flat = state.spheres.x.reshape(-1, 3)
    need = nb.needs_rebuild(x_flat, state.x_ref, system.spec)
    N, K = state.nbrs.idx.shape

    def table(operand):
        x, old = operand
        new = nb.rebuild(x, old, system.spec, _part(system))
        return (new.idx, new.owner, new.start, new.overflow) + nb.history_sources(old, new)

    def same(operand):
        old = operand[1]
        none = old.idx * 0         # (from the list: on several devices it varies as theirs)
        return old.idx, old.owner, old.start, old.overflow, none, none != 0

    every = act.resolve(system.evaluate) == "all"
    with jax.named_scope("rebuild"):
        operand = (x_flat, state.nbrs)
        idx, owner, start, overflow, src, found = (
            select(need, table, same, jax.lax.stop_gradient(operand)) if every
            else member_cond(need, table, same, operand))

        def move(s):
            nbrs = dataclasses.replace(s.nbrs, idx=idx, owner=owner, start=start,
                                       overflow=overflow)
            hist = nb.move_history(s.contacts, src, found, _empty_table(s.contacts, (N, K)))
            return s.replace(nbrs=nbrs, contacts=hist, x_ref=x_flat,
                             n_rebuilds=s.n_rebuilds + 1)

        # under vmap: the move runs when any member rebuilds; each member keeps its own choice
        return (select if every else shared_cond)(need, move, lambda s: s, state)


def step_with_aux(state: DEMState, system: DEMSystem, params: DEMParams, dt,
                  f_ext=None) -> tuple[DEMState, StepAux]:
    """One DEM step of length dt (s) (eqs 2.5-2.6 with all forces) and its :class:`StepAux`
    (the forces of the spheres on the walls, for observers and momentum budgets)."""
    local = lambda s, p, t, f: _step_with_aux(s, system, p, t, f)
    if system.devices > 1:
        return multidevice.split_step(local, system.devices)(state, params, dt, f_ext)
    return local(state, params, dt, f_ext)


def _step_with_aux(state, system, params, dt, f_ext):
    state = maybe_rebuild(state, system)
    force, torque, contacts, walls, bonds, load = total_forces(state, system, params, dt, f_ext)
    m, J = params.sphere_mass, params.sphere_inertia
    bodies = state.bodies
    with jax.named_scope("integrate"):
        sph = state.spheres
        shape = sph.x.shape
        # elementwise on the stored [F, n, 3] layout: no split into components and back
        force, torque = force.reshape(shape), torque.reshape(shape)
        if system.model.rigid:
            body_force, body_torque = rigid_mod.body_force_and_torque(bodies, force, torque)
            bodies = rigid_mod.rigid_update(bodies, body_force, body_torque, m, J, dt)
            spheres = rigid_mod.sphere_kinematics(bodies, m, J)
        else:
            spheres = leapfrog_update(sph, force, torque, m, J, dt)
    new = state.replace(spheres=spheres, contacts=contacts, walls=walls, bonds=bonds,
                        time=state.time + dt, bodies=bodies)
    return new, StepAux(bottom_wall_force=load[0], top_wall_force=load[1])


def step(state: DEMState, system: DEMSystem, params: DEMParams, dt, f_ext=None) -> DEMState:
    """One DEM step of length dt (s) (eqs 2.5-2.6 with all forces): :func:`step_with_aux`
    without its aux (XLA removes the unused outputs)."""
    return step_with_aux(state, system, params, dt, f_ext)[0]


# --------------------------------------------------------------------------- energies
def energies(state: DEMState, system: DEMSystem, params: DEMParams) -> dict:
    """Kinetic (translational, rotational), gravitational potential and bond elastic energy (J)."""
    m, J = params.sphere_mass, params.sphere_inertia
    e_t, e_r = kinetic_energy(state.spheres, m, J)
    out = dict(kinetic_translational=e_t, kinetic_rotational=e_r,
               potential=potential_energy(state.spheres, m, params.gravity))
    out["bond_elastic"] = (bonds_mod.bond_elastic_energy(state.bonds, params)
                           if system.model.has_bonds else jnp.zeros_like(e_t))
    return out


# --------------------------------------------------------------------------- host helpers
def regrow(state: DEMState, system: DEMSystem, factor: float = 1.5) -> DEMState:
    """A copy of ``state`` with a larger pair list (history carried), on the host.

    Every capacity grows by ``factor`` at least, and to ``factor`` times what the current
    positions need: entries per sphere, partners per sphere, spheres per cell.
    """
    x_flat = state.spheres.x.reshape(-1, 3)
    old = state.nbrs
    need = nb.capacities(x_flat, system.spec, min_row=MIN_ROW, parts=system.devices)
    have = (old.cell_list_capacity, old.max_occupancy, old.idx.shape[1])
    caps = tuple(max(int(np.ceil(h * factor)), int(n), h + 1) for h, n in zip(have, need))
    nbrs = _build_lists(x_flat, system, caps)
    D, N = system.devices, x_flat.shape[0]
    lists = lambda t: [jax.tree_util.tree_map(lambda a: np.split(np.asarray(a), D)[d], t)
                       for d in range(D)]
    empty = _empty_table(state.contacts, nbrs.idx.shape)
    hist = [nb.carry_history(o, h, m, e) for o, h, m, e in
            zip(lists(old), lists(state.contacts), lists(nbrs), lists(empty))]
    hist = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *hist) if D > 1 else hist[0]
    new = state.replace(nbrs=nbrs, contacts=hist, x_ref=x_flat)
    return multidevice.place(new, D) if D > 1 else new


def table_capacity(state: DEMState):
    """(entries per sphere, cell-list capacity, partners per sphere) of the state's pair
    list: its static sizes."""
    n = state.nbrs
    return int(n.idx.shape[1]), n.cell_list_capacity, n.max_occupancy


def with_table_capacity(state: DEMState, slots: int, cell_capacity,
                        row_capacity: int | None = None) -> DEMState:
    """A state whose pair list has the given static sizes (contents emptied).

    Used as the template when a checkpoint written after a regrowth is loaded.
    """
    N = state.nbrs.idx.shape[0]
    empty = jnp.full((N, slots), N, state.nbrs.idx.dtype)
    nbrs = dataclasses.replace(
        state.nbrs, idx=empty, owner=empty, start=jnp.zeros_like(state.nbrs.start),
        cell_list_capacity=int(cell_capacity),
        max_occupancy=int(row_capacity or state.nbrs.max_occupancy))
    hist = _empty_table(state.contacts, (N, slots))
    return state.replace(nbrs=nbrs, contacts=hist)


def pad_table(state: DEMState, slots: int, cell_capacity,
              row_capacity: int | None = None) -> DEMState:
    """A copy of ``state`` whose pair list has ``slots`` entries per sphere (>= its own; the
    new entries unused, the pairs and their history kept), the given cell capacity (the
    rebuilds' spheres per cell, >= its own) and partners per sphere (>= its own; default:
    its own), on the host.

    Gives states of different members one static shape (an ensemble's common table). The
    list is compact (entries sorted by owner from the first one on), so the new entries are
    appended after the last: the pairs keep their entries and ``start``.
    """
    old = state.nbrs
    N, K = old.idx.shape
    row_capacity = old.max_occupancy if row_capacity is None else int(row_capacity)
    if slots < K or row_capacity < old.max_occupancy or (
            cell_capacity is not None and cell_capacity < old.cell_list_capacity):
        raise ValueError(f"pad_table: ({slots}, {cell_capacity}, {row_capacity}) is smaller "
                         f"than the list's ({K}, {old.cell_list_capacity}, "
                         f"{old.max_occupancy})")
    n_spheres = state.x_ref.shape[0]
    D = max(1, N // max(n_spheres, 1))      # lists stacked per device (multidevice.py)
    extra = (slots - K) * n_spheres
    if cell_capacity is None:
        cell_capacity = old.cell_list_capacity

    def widen(a, fill):
        # per device: its entries flat, then the new (unused) ones; back to [rows, slots]
        per = a.reshape((D, -1) + a.shape[2:])
        pad = jnp.full((D, extra) + a.shape[2:], fill, a.dtype)
        return jnp.concatenate([per, pad], 1).reshape((N, slots) + a.shape[2:])

    nbrs = dataclasses.replace(old, idx=widen(old.idx, n_spheres), owner=widen(old.owner, n_spheres),
                               cell_list_capacity=int(cell_capacity),
                               max_occupancy=row_capacity)
    hist = jax.tree_util.tree_map(lambda a: widen(a, 0), state.contacts)
    return state.replace(nbrs=nbrs, contacts=hist)


def overflowed(state: DEMState) -> bool:
    return bool(np.any(np.asarray(state.nbrs.did_buffer_overflow)))


def check_finite(state: DEMState, step_index: int) -> None:
    """Raise SimulationError naming the first sphere whose state is not finite."""
    x = np.asarray(state.spheres.x).reshape(-1, 3)
    v = np.asarray(state.spheres.v).reshape(-1, 3)
    bad = ~(np.isfinite(x).all(axis=1) & np.isfinite(v).all(axis=1))
    if bad.any():
        i = int(np.argmax(bad))
        n = state.spheres.x.shape[1]
        raise SimulationError(
            f"non-finite sphere state by step {step_index}: sphere {i} (fibre {i // n}, "
            f"element {i % n}); last finite check passed before this chunk. "
            "Reduce dem.dt_fraction or check the moduli.")
