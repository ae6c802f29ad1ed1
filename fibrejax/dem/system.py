"""The DEM system: state pytree, force assembly, one step, host helpers for long runs.

Data flow of one step (all inside jit, nothing talks to the host):

    positions -> (rebuild neighbour list if a sphere moved > skin/2, carrying
    contact history by partner id) -> sphere-sphere contacts (contact.py)
    + sphere-wall contacts (walls.py) + bonds (bonds.py) + gravity + external
    (gas) force -> leapfrog update (integrate.py)

The step is composed at trace time from what the scene needs: no bonds for
AR = 1, no walls for a wall-free box, no external force for a dry run.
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
from ..batching import batch_max, member_cond, shared_cond
from ..errors import SimulationError
from ..params import DEMModel, DEMParams
from . import bonds as bonds_mod
from . import contact as contact_mod
from . import neighbours as nb
from . import rigid as rigid_mod
from . import walls as walls_mod
from .tangential import MODE_NONE, empty_history
from .integrate import Spheres, kinetic_energy, leapfrog_update, potential_energy

MIN_SLOTS = 8  # minimum neighbour slots per sphere at allocation


@pytree_dataclass
class DEMState:
    """Everything that evolves in a DEM run.

    Attributes:
      spheres: positions (unwrapped: fibres stay contiguous across periodic
        boundaries), half-step velocities and angular velocities, [F, n, 3].
      bonds: accumulated bond forces and moments (bonds.py), [F, n-1, ...].
      contacts: tangential history per neighbour slot, leading shape [N, K] (the
        History record of the model's tangential contact model).
      walls: tangential history per sphere and wall (bottom, top), [N, 2].
      nbrs: the jax-md neighbour list (Dense, upper triangle, bonded pairs masked).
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
    """Static pieces of a DEM scene: the model and the neighbour spec."""

    model: DEMModel = static()
    spec: nb.NeighbourSpec = static()


def make_system(model: DEMModel, params: DEMParams, skin: float | None = None,
                capacity_multiplier: float = 1.5) -> DEMSystem:
    """Static system for ``model`` with the spheres of ``params`` (on the host).

    The neighbour spec is sized by the sphere radius ``float(params.radius)`` (m),
    which must be concrete. ``skin`` (m) defaults to model.skin, or 0.2 sphere
    diameters if that is 0.
    """
    try:
        radius = float(params.radius)
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise ValueError("make_system needs a concrete params.radius (a host value, not a "
                         "tracer or a batch)") from None
    if skin is None:
        skin = model.skin if model.skin > 0 else 0.4 * float(radius)
    spec = nb.make_spec(model.domain.lengths, float(radius), float(skin),
                        model.n_per_fibre, capacity_multiplier, whole_fibre=model.rigid)
    return DEMSystem(model=model, spec=spec)


def init_state(system: DEMSystem, x, v=None, w=None, extra_capacity: int = 0,
               min_slots: int = MIN_SLOTS, params: DEMParams | None = None) -> DEMState:
    """Initial state from positions x [F, n, 3] (m), on the host (allocates the list).

    The table gets max(min_slots, 1.5 x current occupancy) + extra_capacity slots per
    sphere; it is regrown automatically when a run overflows it. A rigid-fibre model
    makes each fibre a rigid body of its spheres (:func:`rigid.bodies_from_spheres`);
    sphere velocities v, w then need ``params`` (the sphere mass and inertia weigh
    them into the body's angular momentum).
    """
    x = jnp.asarray(x, dtype=jnp.result_type(float))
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
    nbrs = _allocate(x_flat, system.spec, extra_capacity, min_slots)
    N = F * n
    return DEMState(
        spheres=Spheres(x=x, v=v, w=w),
        bonds=bonds_mod.init_bonds(F, n, dtype=x.dtype),
        contacts=empty_history(system.model.tangential, nbrs.idx.shape, dtype=x.dtype),
        walls=walls_mod.empty_wall_history(N, system.model.tangential, dtype=x.dtype),
        nbrs=nbrs, x_ref=x_flat, time=jnp.zeros((), x.dtype),
        n_rebuilds=jnp.zeros((), jnp.int32), bodies=bodies)


def at_rest(state: DEMState) -> DEMState:
    """The state with every sphere (and rigid body) at rest: velocities zeroed."""
    sph = state.spheres
    state = state.replace(spheres=sph.replace(v=jnp.zeros_like(sph.v), w=jnp.zeros_like(sph.w)))
    if state.bodies is not None:
        b = state.bodies
        state = state.replace(bodies=b.replace(v=jnp.zeros_like(b.v), L=jnp.zeros_like(b.L)))
    return state


def _allocate(x_flat, spec, extra_capacity, min_slots=MIN_SLOTS):
    nbrs = nb.allocate(x_flat, spec)
    want = max(min_slots, int(np.ceil(nbrs.max_occupancy * spec.capacity_multiplier))) \
        + int(extra_capacity)
    if want > nbrs.idx.shape[1]:
        nbrs = nb.allocate(x_flat, spec, extra_capacity=want - nbrs.max_occupancy)
    return nbrs


# --------------------------------------------------------------------------- forces
def fibre_mass(params: DEMParams, n_per_fibre: int):
    """m_f = n m_s (kg): every fibre of a scene has the same n identical spheres."""
    return n_per_fibre * params.sphere_mass


# Active-slot evaluation. Most neighbour slots hold no contact (the list reaches 2 r + skin,
# a contact needs < 2 r, and rows are padded to the fullest one), so the contact law is
# evaluated only on the slots that touch now or touched at the last step (the "active"
# slots), taken in order in fixed-size chunks; every other slot has exactly the zero force
# and empty history the law gives for delta <= 0. The chunks run in a two-level lax.scan
# whose chunks beyond the number of active slots are skipped by lax.cond, so any number of
# contacts is handled with static shapes, the cost follows the contact count, and the step
# stays differentiable (scan and cond, no while loop). Under vmap (an ensemble) the conds
# test the largest count of the batch (fibrejax.batching.batch_max), so they stay conds:
# the batch runs the chunks its fullest member needs, and a chunk beyond a member's own
# count evaluates none of its slots (no change to its forces or history).
ACTIVE_CHUNKS = 64     # the table is cut into at most this many chunks
MIN_CHUNK = 256        # ... of at least this many slots
# Slots closer than 2 r (1 + TOUCH_MARGIN) are selected: the selection uses a cheaper
# formula than the force law's, so it keeps a margin (the law itself decides contact).
TOUCH_MARGIN = 1e-4


def _chunking(n_slots: int):
    """(chunk size, number of chunks) covering n_slots (static)."""
    size = max(MIN_CHUNK, -(-n_slots // ACTIVE_CHUNKS))
    size = -(-size // 8) * 8
    return size, -(-n_slots // size)


def _active_running(select):
    """Inclusive running count of the active slots of a [N, K] mask, in flat slot order.

    Row sums and their running sum give each row's start; along a row the count is
    summed column by column (unrolled: XLA's cumsum along a short axis is a slow
    reduce-window on CPU). Returns [N * K] int32.
    """
    # materialised first: fused into the running sums, the mask would be recomputed
    # once per later column
    sel = jax.lax.optimization_barrier(select.astype(jnp.int32))
    per_row = jnp.sum(sel, axis=1)
    acc = jnp.cumsum(per_row) - per_row
    along = []
    for k in range(sel.shape[1]):
        acc = acc + sel[:, k]
        along.append(acc)
    return jnp.stack(along, axis=1).reshape(-1)


def _active_slots(running, count, first, size):
    """Flat slot indices of the active slots first .. first + size - 1 (ascending).

    The p-th active slot is the first slot whose running count exceeds p (bisection);
    entries past the last active slot get the out-of-range index len(running).
    """
    p = first + jnp.arange(size, dtype=jnp.int32)
    slot = jnp.searchsorted(running, p, side="right", method="scan").astype(jnp.int32)
    return jnp.where(p < count, slot, running.shape[0])


def _chunked(carry, count, size, n_chunks, compute):
    """carry = compute(carry, k) for the chunks k = 0, 1, ... that hold active slots.

    Two-level scan (groups of chunks) so that skipping costs ~2 sqrt(n_chunks) conds.
    Under vmap the skip tests the batch's largest count (unbatched, so the conds stay conds).
    """
    count = batch_max(count)
    if n_chunks == 1:
        return compute(carry, jnp.int32(0))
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


def _near_partners(x_flat, idx, radius, lengths):
    """[N, K] mask of slots whose partner is closer than 2 r (1 + TOUCH_MARGIN).

    Component-wise minimum-image distances (cheap, vectorised); only a selection.
    """
    N = x_flat.shape[0]
    valid = idx < N
    j = jnp.where(valid, idx, 0)
    d2 = jnp.zeros(idx.shape, x_flat.dtype)
    for a in range(3):
        c = x_flat[:, a]
        da = c[j] - c[:, None]
        L = float(lengths[a])
        if a != 1:
            da = da - L * jnp.round(da / L)
        d2 = d2 + da * da
    lim = (2.0 * radius) ** 2 * (1.0 + TOUCH_MARGIN)
    return valid & (d2 < lim)


def _pair_geometry(xi, xj, vi, vj, wi, wj, ok, r, lengths):
    """Normal n (i -> j), overlap delta (m), lever arm, contact-point relative velocity
    and the mask of usable pairs (valid partner at a non-zero distance)."""
    d = nb.minimum_image(xj - xi, lengths)
    dist2 = jnp.sum(d * d, axis=-1)
    ok = ok & (dist2 > 0)
    dist = jnp.sqrt(jnp.where(ok, dist2, 1.0))
    n = d / dist[..., None]
    delta = jnp.where(ok, 2.0 * r - dist, -1.0)
    arm = (r - 0.5 * jnp.maximum(delta, 0.0))[..., None] * n  # centre -> contact point
    v_rel = (vi + jnp.cross(wi, arm)) - (vj + jnp.cross(wj, -arm))
    return n, delta, arm, v_rel, ok


def pair_contact_forces(x_flat, v_flat, w_flat, idx, hist, params: DEMParams,
                        model: DEMModel, dt):
    """Sphere-sphere contact forces and torques from the neighbour table.

    Hertz / Mindlin-Deresiewicz (contact.py) for every slot (i, k) with partner
    j = idx[i, k] > i; the reaction goes to j by a scatter-add. Damping uses the
    fibres' effective mass m_f* = m_f / 2 (eqs 2.7-2.8).
    Returns force [N, 3] (N), torque [N, 3] (N m), new history [N, K].

    Only the slots in contact now or at the last step are evaluated (compact list,
    see ACTIVE_CHUNKS); the others have zero force and keep their empty history,
    exactly as the law gives for delta <= 0.
    """
    N, K = idx.shape
    M = N * K
    r = params.radius
    lengths = model.domain.lengths
    if M == 0:
        z = jnp.zeros_like(x_flat)
        return z, z, hist
    select = _near_partners(x_flat, idx, r, lengths) | (hist.mode != MODE_NONE)
    running = _active_running(select)
    count = running[-1]
    size, n_chunks = _chunking(M)
    idx_flat = idx.reshape(-1)
    E_star, G_star = contact_mod.effective_moduli(params)
    m_f = fibre_mass(params, model.n_per_fibre)

    def compute(carry, k):
        force, torque, h_flat = carry
        s = _active_slots(running, count, k * size, size)
        live = s < M
        sc = jnp.minimum(s, M - 1)
        i = sc // K
        j = jnp.where(live, idx_flat[sc], i)
        ok = live & (j < N)
        j = jnp.where(ok, j, 0)
        # all reads of the chunk happen before the barrier, all writes after it, so that
        # XLA updates the carried history in place (no copy of the table per chunk)
        h = jax.tree_util.tree_map(lambda a: a[sc], h_flat)
        gathered = (x_flat[i], x_flat[j], v_flat[i], v_flat[j], w_flat[i], w_flat[j])
        gathered, h, ok, i, j = jax.lax.optimization_barrier((gathered, h, ok, i, j))
        n, delta, arm, v_rel, ok = _pair_geometry(*gathered, ok, r, lengths)
        f, h_new = contact_mod.contact_force(
            n, delta, v_rel, h, R_eff=0.5 * r, m_eff=0.5 * m_f, E_eff=E_star,
            G_eff=G_star, mu=params.mu, beta_c=params.beta_c, dt=dt, model=model.tangential,
            normal_clamp=model.normal_clamp)
        f = jnp.where(ok[..., None], f, 0.0)
        t = jnp.cross(arm, f)  # torque on i; equals the torque on j (see module doc)
        both = jnp.concatenate([i, j])
        force = force.at[both].add(jnp.concatenate([f, -f]))
        torque = torque.at[both].add(jnp.concatenate([t, t]))
        h_flat = jax.tree_util.tree_map(lambda a, b: a.at[s].set(b, mode="drop"), h_flat, h_new)
        return force, torque, h_flat

    zero = jnp.zeros_like(x_flat)
    h_flat = jax.tree_util.tree_map(lambda a: a.reshape((M,) + a.shape[2:]), hist)
    force, torque, h_flat = _chunked((zero, zero, h_flat), count, size, n_chunks, compute)
    new_hist = jax.tree_util.tree_map(lambda a: a.reshape((N, K) + a.shape[1:]), h_flat)
    return force, torque, new_hist


def pair_contact_forces_all_slots(x_flat, v_flat, w_flat, idx, hist, params: DEMParams,
                                  model: DEMModel, dt):
    """Reference form of :func:`pair_contact_forces`: the law on every slot of the table.

    Same results to round-off (summation order); kept to check the compact path.
    """
    N = x_flat.shape[0]
    valid = idx < N
    j = jnp.where(valid, idx, 0)
    r = params.radius
    n, delta, arm, v_rel, ok = _pair_geometry(
        x_flat[:, None, :], x_flat[j], v_flat[:, None, :], v_flat[j], w_flat[:, None, :],
        w_flat[j], valid, r, model.domain.lengths)
    E_star, G_star = contact_mod.effective_moduli(params)
    m_f = fibre_mass(params, model.n_per_fibre)
    f_ij, new_hist = contact_mod.contact_force(
        n, delta, v_rel, hist, R_eff=0.5 * r, m_eff=0.5 * m_f, E_eff=E_star,
        G_eff=G_star, mu=params.mu, beta_c=params.beta_c, dt=dt, model=model.tangential,
            normal_clamp=model.normal_clamp)
    f_ij = jnp.where(ok[..., None], f_ij, 0.0)
    t_ij = jnp.cross(arm, f_ij)
    force = jnp.sum(f_ij, axis=1).at[j.reshape(-1)].add(-f_ij.reshape(-1, 3))
    torque = jnp.sum(t_ij, axis=1).at[j.reshape(-1)].add(t_ij.reshape(-1, 3))
    return force, torque, new_hist


def wall_contact_forces(x_flat, v_flat, w_flat, wall_hist, params: DEMParams, model: DEMModel,
                        dt):
    """Sphere-wall contact forces and torques (walls.py) on the spheres that need them.

    Only spheres within r (1 + TOUCH_MARGIN) of a wall, or with a live wall history, are
    evaluated (compact chunks as for the pairs); the others get exactly the zero force
    and empty history of walls.wall_forces. Returns force [N, 3] (N), torque [N, 3]
    (N m), new wall history [N, 2], and the total force of the spheres on the bottom
    and on the top wall [2, 3] (N), minus the sum of the walls' forces on the spheres.
    """
    N = x_flat.shape[0]
    r = params.radius
    Ly = model.domain.lengths[1]
    top = model.domain.top_wall
    m_f = fibre_mass(params, model.n_per_fibre)
    if N == 0:
        return x_flat, x_flat, wall_hist, jnp.zeros((2, 3), x_flat.dtype)
    y = x_flat[:, 1]
    reach = r * (1.0 + TOUCH_MARGIN)
    near = y < reach
    if top:
        near = near | (y > Ly - reach)
    select = (near | jnp.any(wall_hist.mode != MODE_NONE, axis=1))[:, None]
    running = _active_running(select)
    size, n_chunks = _chunking(N)
    parked = jnp.array([0.0, 0.5 * Ly, 0.0], x_flat.dtype)   # no wall reaches mid-height

    def compute(carry, k):
        force, torque, h_flat, load = carry
        s = _active_slots(running, running[-1], k * size, size)
        live = s < N
        sc = jnp.minimum(s, N - 1)
        xs = jnp.where(live[:, None], x_flat[sc], parked)
        h = jax.tree_util.tree_map(lambda a: a[sc], h_flat)
        xs, vs, ws, h = jax.lax.optimization_barrier((xs, v_flat[sc], w_flat[sc], h))
        f, t, h_new = walls_mod.wall_forces(xs, vs, ws, r, m_f, h, params, Ly, top, dt,
                                            model.tangential, model.normal_clamp)
        force = force.at[s].add(jnp.sum(f, axis=1), mode="drop")
        torque = torque.at[s].add(jnp.sum(t, axis=1), mode="drop")
        h_flat = jax.tree_util.tree_map(lambda a, b: a.at[s].set(b, mode="drop"), h_flat, h_new)
        # parked (not live) entries are far from both walls: their force is exactly 0
        return force, torque, h_flat, load - jnp.sum(f, axis=0)

    zero = jnp.zeros_like(x_flat)
    return _chunked((zero, zero, wall_hist, jnp.zeros((2, 3), x_flat.dtype)), running[-1], size,
                    n_chunks, compute)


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
    """Force and torque on every sphere ([F, n, 3]) and the updated histories.

    Sum of contacts, walls, bonds, gravity m_s g and an optional external force
    f_ext [F, n, 3] (N) such as the gas force of eq 2.13 (eqs 2.5-2.6). Returns
    (force, torque, contacts, walls, bonds, wall_load) with wall_load [2, 3] (N) the
    force of the spheres on the bottom and on the top wall.
    """
    model = system.model
    sph = state.spheres
    shape = sph.x.shape
    x, v, w = (a.reshape(-1, 3) for a in (sph.x, sph.v, sph.w))
    force, torque, contacts = pair_contact_forces(
        x, v, w, state.nbrs.idx, state.contacts, params, model, dt)
    walls = state.walls
    wall_load = jnp.zeros((2, 3), x.dtype)
    if model.walls:
        fw, tw, walls, wall_load = wall_contact_forces(x, v, w, state.walls, params, model, dt)
        force, torque = force + fw, torque + tw
    force, torque = force.reshape(shape), torque.reshape(shape)
    bonds = state.bonds
    if model.has_bonds:
        fb, tb, bonds = bonds_mod.bond_forces(sph.x, sph.v, sph.w, state.bonds, params, dt)
        force, torque = force + fb, torque + tb
    force = force + params.sphere_mass * params.gravity
    if f_ext is not None:
        force = force + f_ext
    return force, torque, contacts, walls, bonds, wall_load


def _empty_table(hist, shape):
    """An all-zero record with the structure of ``hist`` (any History) and leading ``shape``."""
    return jax.tree_util.tree_map(lambda a: jnp.zeros(tuple(shape) + a.shape[2:], a.dtype), hist)


def maybe_rebuild(state: DEMState, system: DEMSystem) -> DEMState:
    """Rebuild the neighbour list if needed, carrying history to the new slots.

    In two conds: the new table (integers: partner indices, overflow bits, the old slot
    of each new pair) and then the state moved onto it. Under vmap (an ensemble) each
    member builds its own table only when it needs one (fibrejax.batching.member_cond),
    and the cheap move runs once for the batch, each member keeping its own choice.
    """
    x_flat = state.spheres.x.reshape(-1, 3)
    need = nb.needs_rebuild(x_flat, state.x_ref, system.spec)
    N, K = state.nbrs.idx.shape

    def table(operand):
        x, nbrs = operand
        new = nb.rebuild(x, nbrs, system.spec)
        return (new.idx, new.error) + tuple(nb.history_sources(nbrs.idx, new.idx))

    def same(operand):
        nbrs = operand[1]
        return (nbrs.idx, nbrs.error, jnp.zeros((N, K), jnp.int32), jnp.zeros((N, K), bool))

    idx, error, src, found = member_cond(need, table, same, (x_flat, state.nbrs))

    def rebuild(s):
        nbrs = dataclasses.replace(s.nbrs, idx=idx, error=error,
                                   reference_position=nb.hash_positions(x_flat, system.spec))
        hist = nb.move_history(s.contacts, src, found, _empty_table(s.contacts, idx.shape))
        return s.replace(nbrs=nbrs, contacts=hist, x_ref=x_flat, n_rebuilds=s.n_rebuilds + 1)

    # under vmap: the move runs when any member rebuilds; each member keeps its own choice
    return shared_cond(need, rebuild, lambda s: s, state)


def step_with_aux(state: DEMState, system: DEMSystem, params: DEMParams, dt,
                  f_ext=None) -> tuple[DEMState, StepAux]:
    """One DEM step of length dt (s) (eqs 2.5-2.6 with all forces) and its :class:`StepAux`
    (the forces of the spheres on the walls, for observers and momentum budgets)."""
    state = maybe_rebuild(state, system)
    force, torque, contacts, walls, bonds, load = total_forces(state, system, params, dt, f_ext)
    m, J = params.sphere_mass, params.sphere_inertia
    bodies = state.bodies
    if system.model.rigid:
        body_force, body_torque = rigid_mod.body_force_and_torque(bodies, force, torque)
        bodies = rigid_mod.rigid_update(bodies, body_force, body_torque, m, J, dt)
        spheres = rigid_mod.sphere_kinematics(bodies, m, J)
    else:
        spheres = leapfrog_update(state.spheres, force, torque, m, J, dt)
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
    """A copy of ``state`` with a larger neighbour table (history carried), on the host."""
    x_flat = state.spheres.x.reshape(-1, 3)
    old_k = state.nbrs.idx.shape[1]
    fresh = nb.allocate(x_flat, system.spec)
    want = max(int(np.ceil(old_k * factor)), int(np.ceil(fresh.max_occupancy * factor)),
               old_k + 2)
    nbrs = nb.allocate(x_flat, system.spec, extra_capacity=want - fresh.max_occupancy)
    empty = _empty_table(state.contacts, nbrs.idx.shape)
    hist = nb.carry_history(state.nbrs.idx, state.contacts, nbrs.idx, empty)
    return state.replace(nbrs=nbrs, contacts=hist, x_ref=x_flat)


def table_capacity(state: DEMState):
    """(slots per sphere, cell-list capacity) of the state's neighbour table (static sizes)."""
    return int(state.nbrs.idx.shape[1]), state.nbrs.cell_list_capacity


def with_table_capacity(state: DEMState, slots: int, cell_capacity) -> DEMState:
    """A state whose neighbour table has the given static sizes (contents emptied).

    Used as the template when a checkpoint written after a regrowth is loaded.
    """
    import dataclasses
    N = state.nbrs.idx.shape[0]
    nbrs = dataclasses.replace(state.nbrs, idx=jnp.full((N, slots), N, state.nbrs.idx.dtype),
                               max_occupancy=slots, cell_list_capacity=cell_capacity)
    hist = _empty_table(state.contacts, (N, slots))
    return state.replace(nbrs=nbrs, contacts=hist)


def pad_table(state: DEMState, slots: int, cell_capacity) -> DEMState:
    """A copy of ``state`` whose neighbour table has ``slots`` slots per sphere (>= its own;
    the new slots empty, the pairs and their history kept) and the given cell-list
    capacity (the rebuilds' cell size, >= its own), on the host.

    Gives states of different members one static shape (an ensemble's common table).
    """
    N, K = state.nbrs.idx.shape
    if slots < K:
        raise ValueError(f"pad_table: {slots} slots is fewer than the table's {K}")
    extra = slots - K
    idx = jnp.concatenate([state.nbrs.idx, jnp.full((N, extra), N, state.nbrs.idx.dtype)], 1)
    hist = jax.tree_util.tree_map(
        lambda a: jnp.concatenate([a, jnp.zeros((N, extra) + a.shape[2:], a.dtype)], 1),
        state.contacts)
    nbrs = dataclasses.replace(state.nbrs, idx=idx, max_occupancy=slots,
                               cell_list_capacity=cell_capacity)
    return state.replace(nbrs=nbrs, contacts=hist)


def overflowed(state: DEMState) -> bool:
    return bool(state.nbrs.did_buffer_overflow)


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
