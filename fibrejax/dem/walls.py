"""Sphere-wall contacts with the flat walls y = 0 (bottom) and y = Ly (top).

A wall is treated as a sphere of infinite radius and infinite mass made of the
fibres' material: the same normal law / tangential model of
:func:`fibrejax.dem.contact.contact_force` (the model's
:class:`~fibrejax.dem.contact.ContactLaw`, ``contact_law(model, params, wall=True)``)
with ``R* = r`` (the sphere radius), ``E*``, ``G*`` from
:func:`~fibrejax.dem.contact.effective_moduli` (identical materials), ``m_f*`` = the
mass of the sphere's fibre, the wall friction coefficient ``params.mu_wall`` and the
contact damping ``params.beta_c`` (eqs 2.7-2.8). Walls are at rest. The contact point
lies at ``r - delta/2`` from the sphere centre along the normal (both bodies deform
alike), which is the lever arm of the wall's tangential force. SI units.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import active as act
from . import vectors as vec
from .contact import ContactLaw, contact_force_components, contact_law, effective_moduli
from .tangential import empty_history, from_components, to_components

BOTTOM, TOP = 0, 1  # slot index of each wall in the history's second axis


def empty_wall_history(n_spheres, model=None, dtype=None):
    """All-empty wall contact history of the tangential ``model`` (a name or class; None:
    the registry's default), leading shape [n_spheres, 2] (bottom, top)."""
    if int(n_spheres) < 0:
        raise ValueError(f"n_spheres must be >= 0, got {n_spheres}")
    return empty_history(model, (int(n_spheres), 2), dtype)


def wall_overlaps(y, radius, Ly, y_lo=None):
    """Overlaps (m) with the bottom wall y = 0 and the top wall y = Ly, [N, 2].

    ``delta_bottom = r - y`` and ``delta_top = y + r - Ly``; positive in contact. With
    compensated positions (y + y_lo, fibrejax.dem.integrate) the float32 difference
    y - Ly near the top wall is exact and y_lo is added after it.
    """
    if y_lo is None:
        return jnp.stack([radius - y, y + radius - Ly], axis=-1)
    return jnp.stack([(radius - y) - y_lo, ((y - Ly) + y_lo) + radius], axis=-1)


def wall_forces(x, v, w, radius, fibre_mass, wall_hist, params, Ly, top_wall: bool,
                dt, model=None, normal_clamp=False, normal=None):
    """Contact forces and moments of each wall on every sphere, on [N, 3] arrays.

    A convenience for two-body drivers and tests: the law of the normal law ``normal``
    and the tangential ``model`` (names or classes; None: the registries' defaults) with
    ``params``' materials and law constants; the DEM step calls
    :func:`wall_forces_components` with its model's :class:`ContactLaw`.

    Args:
      x, v, w: positions (m), velocities (m/s), angular velocities (rad/s), flat [N, 3].
      radius: sphere radius r (m), scalar or [N].
      fibre_mass: mass of each sphere's fibre (kg), scalar or [N] (the m_f* of
        eqs 2.7-2.8 against an immovable wall).
      wall_hist: History of the tangential ``model`` with leading shape [N, 2]
        (slot 0 the bottom wall, slot 1 the top wall), :func:`empty_wall_history`.
      params: :class:`fibrejax.dem.params.DEMParams` (E_c, nu_c, mu_wall, beta_c used).
      Ly: height of the top wall (m).
      top_wall: static; when False only the bottom wall acts (the top slot stays
        empty and costs nothing).
      dt: DEM time step (s).
      model: tangential model, a name registered in
        fibrejax.dem.tangential.TANGENTIAL_MODELS or its class (static; None: the default).
      normal_clamp: clamp the net normal force at >= 0 (static), see contact_force.
      normal: normal law, a name registered in fibrejax.dem.normal.NORMAL_LAWS or its
        class (static; None: the default, Hertz).

    Returns:
      (force [N, 2, 3] (N) and torque [N, 2, 3] (N m) of the bottom and the top wall
      on each sphere (the top column is 0 without a top wall), new wall history [N, 2]).
    """
    x = jnp.asarray(x)
    if x.ndim != 2 or x.shape[-1] != 3:
        raise ValueError(f"x must have shape [N, 3], got {x.shape}")
    n_sph = x.shape[0]
    if wall_hist.mode.shape != (n_sph, 2):
        raise ValueError(f"wall_hist must have leading shape ({n_sph}, 2), "
                         f"got {wall_hist.mode.shape}")
    r = jnp.broadcast_to(jnp.asarray(radius, x.dtype), (n_sph,))
    m_f = jnp.broadcast_to(jnp.asarray(fibre_mass, x.dtype), (n_sph,))
    e_star, g_star = effective_moduli(params)
    law = ContactLaw.create(e_star, g_star, params.mu_wall, params.beta_c, normal, model,
                            params.normal_constants, params.tangential_constants, normal_clamp)
    f, t, new_hist = wall_forces_components(
        law, vec.split(x), vec.split(v), vec.split(w), r, m_f, to_components(wall_hist), Ly,
        top_wall, dt)
    join = lambda cols: jnp.stack([vec.join(c) for c in cols], axis=1)     # [N, 2, 3]
    both = jax.tree.map(lambda *c: jnp.stack(c, axis=1), *new_hist)
    return join(f), join(t), from_components(both)


def wall_forces_components(law: ContactLaw, x, v, w, radius, fibre_mass, wall_hist, Ly,
                           top_wall: bool, dt, y_lo=None):
    """:func:`wall_forces` on (x, y, z) component tuples of [...] arrays, with the walls'
    :class:`~fibrejax.dem.contact.ContactLaw` ``law`` (friction mu_wall).

    ``radius`` and ``fibre_mass`` broadcast against the components; ``wall_hist`` is a
    History with leading shape [..., 2] in component form. Returns per wall (bottom,
    top) the force, torque (component tuples) and History (component form, leading
    shape [...]): (f_bottom, f_top), (t_bottom, t_top), (h_bottom, h_top); the top
    wall's are zero and empty without a top wall. ``y_lo``: the low part of compensated
    heights (:func:`wall_overlaps`).
    """
    W = 2 if top_wall else 1
    y = x[1]
    zero = jnp.zeros_like(y)
    # the walls stacked along a new leading axis [W, ...]: one evaluation of the law
    stack = lambda per_wall: jnp.stack([per_wall(k) for k in range(W)])
    lift = lambda a: jnp.broadcast_to(a, (W,) + y.shape)
    delta = stack(lambda k: wall_overlaps(y, radius, Ly, y_lo)[..., k])
    sgn = jnp.array([-1.0, 1.0][:W], y.dtype).reshape((W,) + (1,) * y.ndim)   # outward, y
    n = (lift(zero), jnp.broadcast_to(sgn, delta.shape), lift(zero))
    lever = vec.scale(lift(radius) - 0.5 * delta, n)                # centre -> contact point
    v_rel = vec.add(tuple(map(lift, v)), vec.cross(tuple(map(lift, w)), lever))   # wall at rest
    hist = jax.tree.map(lambda h: jnp.moveaxis(h[..., :W], -1, 0), wall_hist)
    f, new = contact_force_components(law, n, delta, v_rel, hist, lift(radius),
                                      lift(fibre_mass), dt)
    t = vec.cross(lever, f)
    wall = lambda tree, k: jax.tree.map(lambda a: a[k], tree)
    forces = [wall(f, k) for k in range(W)]
    torques = [wall(t, k) for k in range(W)]
    hists = [wall(new, k) for k in range(W)]
    if not top_wall:   # the top column is zero, and its history slot stays empty
        forces.append((zero, zero, zero))
        torques.append((zero, zero, zero))
        hists.append(jax.tree.map(jnp.zeros_like, hists[0]))
    return tuple(forces), tuple(torques), tuple(hists)


def wall_contact_forces(x_flat, v_flat, w_flat, wall_hist, params, model, dt,
                        evaluate: str = "auto", acc=None, x_lo=None):
    """Sphere-wall contact forces and torques of the DEM step (model: a DEMModel).

    ``evaluate="active"`` (CPU) evaluates only the spheres within r (1 + TOUCH_MARGIN) of
    a wall or with a live wall history, in chunks that skip the rest
    (:mod:`fibrejax.dem.active`); the others get exactly the zero force and empty history
    of :func:`wall_forces`. ``"all"`` (GPU) evaluates every sphere at once, with no loop
    and no conditional. Returns force [N, 3] (N), torque [N, 3] (N m), new wall history
    [N, 2], and the total force of the spheres on the bottom and on the top wall [2, 3]
    (N), minus the sum of the walls' forces on the spheres. ``x_lo`` [N, 3]: the low
    parts of compensated positions (fibrejax.dem.integrate).
    """
    N = x_flat.shape[0]
    r = params.radius
    Ly = model.domain.lengths[1]
    top = model.domain.top_wall
    m_f = model.n_per_fibre * params.sphere_mass
    acc = jnp.zeros((N, 6), x_flat.dtype) if acc is None else acc
    if N == 0:
        return acc, wall_hist, jnp.zeros((2, 3), x_flat.dtype)
    comps = tuple(vec.split(a) for a in (x_flat, v_flat, w_flat))
    y_lo = None if x_lo is None else x_lo[:, 1]
    wall_law = contact_law(model, params, wall=True)

    def law(at, live, h):
        """rows [B, 6] (force, torque on the spheres at ``at``), new History, wall loads."""
        take = lambda c: tuple(jnp.where(live, a[at], p) for a, p in zip(c, parked))
        xs, vs, ws = vec.materialize((take(comps[0]), take(comps[1]), take(comps[2])))
        lo = None if y_lo is None else vec.materialize(jnp.where(live, y_lo[at], 0.0))
        f, t, new = wall_forces_components(wall_law, xs, vs, ws, r, m_f, to_components(h), Ly,
                                           top, dt, y_lo=lo)
        f, t, new = vec.materialize((f, t, new))
        rows = jnp.stack(vec.add(f[0], f[1]) + vec.add(t[0], t[1]), axis=1)
        both = from_components(jax.tree.map(lambda *c: jnp.stack(c, axis=-1), *new))
        load = -jnp.stack([jnp.stack([jnp.sum(c) for c in fk]) for fk in f])
        return rows, both, load

    # parked (not live) entries sit at mid-height, where no wall reaches: force exactly 0
    parked = (0.0, 0.5 * Ly, 0.0)
    if act.resolve(evaluate) == "all":
        every = jnp.arange(N, dtype=jnp.int32)
        rows, new, load = law(every, jnp.ones((N,), bool), wall_hist)
        return acc + rows, new, load

    y = comps[0][1]
    reach = r * (1.0 + act.TOUCH_MARGIN)
    near = y < reach
    if top:
        near = near | (y > Ly - reach)
    select = near | jnp.any(wall_hist.mode != 0, axis=1)
    size, n_chunks = act.chunking(N)
    index, count = act.active_index(select, size, n_chunks)

    def compute(carry, k):
        acc, h_all, load = carry
        s = act.chunk_of(index, k, size)
        live = s < N
        sc = jnp.minimum(s, N - 1)
        h = vec.materialize(jax.tree_util.tree_map(lambda a: a[sc], h_all))
        rows, new, dload = law(sc, live, h)
        acc = act.scatter_rows(acc, s, rows)
        h_all = jax.tree_util.tree_map(lambda a, b: a.at[s].set(b, mode="drop"), h_all, new)
        return acc, h_all, load + dload

    return act.chunked((acc, wall_hist, jnp.zeros((2, 3), x_flat.dtype)), count, size,
                       n_chunks, compute)
