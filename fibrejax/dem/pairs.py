"""Sphere-sphere contact forces over the compact pair list (eqs 2.7-2.8 via contact.py).

Every entry p of the list (:class:`fibrejax.dem.neighbours.PairList`) is a pair
i = owner[p] < j = idx[p]; its tangential history lives in entry p of the history
table (leaves of leading shape [N, K], entries flat). For an entry the pass gathers
the two spheres' positions, velocities and spins (components: 1-D gathers), forms
the pair's geometry (normal i -> j with the x/z minimum image, overlap
delta = 2 r - |d|, lever arm r - delta/2 to the contact point, contact-point
relative velocity), evaluates :func:`fibrejax.dem.contact.contact_force_components`
with the model's :class:`~fibrejax.dem.contact.ContactLaw` (made once per pass), R* = r/2
and the fibres' effective mass m_f* = m_f/2 (eqs 2.7-2.8), and adds
the force F to i, -F to j and the torque arm x F to both (the arms of i and j are
opposite and so are their forces) with one scatter of [F, M] rows per side.

``evaluate="active"`` (CPU) evaluates only the entries that touch now (within
2 r (1 + TOUCH_MARGIN), a cheap test) or touched at the last step (a live history),
in chunks that skip the rest (:mod:`fibrejax.dem.active`); ``evaluate="all"`` (GPU)
evaluates every entry at once, with no loop and no conditional. Both give the same
forces and histories up to the order of summation (the law gives exactly zero force
and an empty history where delta <= 0).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import active as act
from . import vectors as vec
from .contact import contact_force_components, contact_law
from .neighbours import PairList
from .tangential import MODE_NONE, from_components, to_components

_SIGN_J = (-1.0, -1.0, -1.0, 1.0, 1.0, 1.0)    # on j: -F, +torque


def _periodic(d, lengths):
    """x/z minimum image of a displacement given as components."""
    Lx, _, Lz = (float(v) for v in lengths)
    return (d[0] - Lx * jnp.round(d[0] / Lx), d[1], d[2] - Lz * jnp.round(d[2] / Lz))


def pair_law(i, j, ok, hist, comps, params, model, law, dt):
    """Forces on i, torques and new histories of the pairs (i, j) (component tuples).

    ``law``: the spheres' :class:`fibrejax.dem.contact.ContactLaw`; ``comps`` = (x, v, w)
    or (x, v, w, x_lo) of every sphere as component tuples of [N] arrays (x_lo: the low
    parts of compensated positions, fibrejax.dem.integrate); ``ok`` marks usable entries
    (others get zero force and an empty history); ``hist`` is the entries' History in
    component form. Returns (force on i, torque on i and on j,
    new History), each of the entries' shape.
    """
    x, v, w = comps[:3]
    take = lambda c, at: tuple(a[at] for a in c)
    gathered = (take(x, i), take(x, j), take(v, i), take(v, j), take(w, i), take(w, j))
    if len(comps) > 3:
        gathered += (take(comps[3], i), take(comps[3], j))
    gathered = vec.materialize(gathered)
    xi, xj, vi, vj, wi, wj = gathered[:6]
    r = params.radius
    # the minimum image of the float32 parts, then their low parts: an exact separation
    d = _periodic(vec.sub(xj, xi), model.domain.lengths)
    if len(comps) > 3:
        d = vec.add(d, vec.sub(gathered[7], gathered[6]))
    dist2 = vec.dot(d, d)
    ok = ok & (dist2 > 0)
    dist = jnp.sqrt(jnp.where(ok, dist2, 1.0))
    n = tuple(c / dist for c in d)
    delta = jnp.where(ok, 2.0 * r - dist, -1.0)
    arm = vec.scale(r - 0.5 * jnp.maximum(delta, 0.0), n)      # centre of i -> contact point
    v_rel = vec.sub(vec.add(vi, vec.cross(wi, arm)), vec.add(vj, vec.cross(wj, vec.neg(arm))))
    n, delta, arm, v_rel, ok = vec.materialize((n, delta, arm, v_rel, ok))
    m_f = model.n_per_fibre * params.sphere_mass
    f, new = contact_force_components(law, n, delta, v_rel, hist, R_eff=0.5 * r,
                                      m_eff=0.5 * m_f, dt=dt)
    f = vec.where(ok, f, 0.0)
    f, new = vec.materialize((f, new))
    return f, vec.cross(arm, f), new


def _rows(f, t):
    """[B, 6] rows (F, torque) of the entries, computed once before they are stacked."""
    return jnp.stack(vec.materialize(f + t), axis=1)


def _flat(hist):
    """History leaves [N, K, ...] -> entries [N K, ...]."""
    return jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), hist)


def _take(h_flat, at):
    """The records of the entries ``at`` of a flat History table, in component form
    (a vector field is gathered as rows [B, 3] and then split into its columns: on the
    peer bed faster than three 1-D gathers, benchmarks/README.md)."""
    def take(leaf):
        if leaf.ndim == 2:
            rows = leaf[at]
            return tuple(rows[:, c] for c in range(leaf.shape[1]))
        return leaf[at]
    return jax.tree_util.tree_map(take, h_flat)


def _put(h_flat, at, new):
    """The flat History table with the records ``new`` (component form) written at ``at``
    (entries >= the table's length are dropped)."""
    def put(leaf, rec):
        if leaf.ndim == 2:
            return leaf.at[at].set(jnp.stack(rec, axis=1), mode="drop")
        return leaf.at[at].set(rec, mode="drop")
    return jax.tree_util.tree_map(put, h_flat, new)


def pair_contact_forces(x_flat, v_flat, w_flat, pairs: PairList, hist, params, model, dt,
                        evaluate: str = "auto", acc=None, x_lo=None):
    """Contact forces (N) and torques (N m) of all pairs, and the new history.

    ``hist``: the list's History table (leading shape [N, K]); ``evaluate``: "active",
    "all" or "auto" (module docstring). Returns (acc [N, 6], new history): the force
    (columns 0-2) and torque (3-5) on every sphere, added to ``acc`` if given.
    ``x_lo`` [N, 3]: the low parts of compensated positions (fibrejax.dem.integrate).
    """
    N, K = pairs.idx.shape
    M = N * K
    acc = jnp.zeros((N, 6), x_flat.dtype) if acc is None else acc
    if M == 0:
        return acc, hist
    comps = tuple(vec.split(a) for a in (x_flat, v_flat, w_flat)
                  + (() if x_lo is None else (x_lo,)))
    owner, partner = pairs.owner.reshape(-1), pairs.idx.reshape(-1)
    flat = _flat(hist)
    sign = jnp.asarray(_SIGN_J, x_flat.dtype)
    law = contact_law(model, params)
    if act.resolve(evaluate) == "all":
        ok = partner < N
        f, t, new = pair_law(jnp.minimum(owner, N - 1), jnp.minimum(partner, N - 1), ok,
                             to_components(flat), comps, params, model, law, dt)
        rows = _rows(f, t)
        acc = act.scatter_rows(acc, jnp.where(ok, owner, N), rows)
        acc = act.scatter_rows(acc, jnp.where(ok, partner, N), rows * sign)
        new_flat = from_components(new)
    else:
        acc, new_flat = _active_pass(acc, pairs, owner, partner, flat, comps, params, model,
                                     law, dt, sign)
    new_hist = jax.tree_util.tree_map(lambda a, b: a.reshape(b.shape), new_flat, hist)
    return acc, new_hist


def _near(owner, partner, x, radius, lengths):
    """Entries whose spheres are closer than 2 r (1 + TOUCH_MARGIN): a selection only."""
    N = x[0].shape[0]
    i, j = jnp.minimum(owner, N - 1), jnp.minimum(partner, N - 1)
    d = [c[j] - c[i] for c in x]
    for a in (0, 2):                                    # minimum image, by multiplications
        L = float(lengths[a])
        d[a] = d[a] - L * jnp.round(d[a] * (1.0 / L))
    lim = (2.0 * radius) ** 2 * (1.0 + act.TOUCH_MARGIN)
    return (partner < N) & (vec.dot(d, d) < lim)


def _active_entries(owner, partner, mode, x, radius, lengths, pairs, size, n_chunks):
    """The active entries (touching now or live) of the list, listed in order
    (:func:`fibrejax.dem.active.selected_index`), and their number.

    Tested chunk by chunk, only on the chunks that hold pairs (the entries beyond the
    list's count are unused, with empty histories).
    """
    M, N = owner.shape[0], x[0].shape[0]
    total = size * n_chunks
    pad = lambda a, v: jnp.pad(a, (0, total - M), constant_values=v)
    o, p, m = pad(owner, N), pad(partner, N), pad(mode, MODE_NONE)

    def test(k):
        part = lambda a: jax.lax.dynamic_slice_in_dim(a, k * size, size)
        return _near(part(o), part(p), x, radius, lengths) | (part(m) != MODE_NONE)

    return act.selected_index(test, pairs.count, size, n_chunks, M)


def _active_pass(acc, pairs, owner, partner, flat, comps, params, model, law, dt, sign):
    """The law on the active entries only, in chunks (module docstring)."""
    M = owner.shape[0]
    N = acc.shape[0]
    size, n_chunks = act.chunking(M)
    index, count = _active_entries(owner, partner, flat.mode, comps[0], params.radius,
                                   model.domain.lengths, pairs, size, n_chunks)

    def compute(carry, k):
        acc, h_flat = carry
        s = act.chunk_of(index, k, size)
        live = s < M
        sc = jnp.minimum(s, M - 1)
        i, j = owner[sc], partner[sc]
        ok = live & (j < N)
        # all reads of the chunk happen before the barrier, all writes after it, so that
        # XLA updates the carried history in place (no copy of the table per chunk)
        h = _take(h_flat, sc)
        h, i, j, ok = vec.materialize((h, i, j, ok))
        f, t, new = pair_law(jnp.minimum(i, N - 1), jnp.minimum(j, N - 1), ok, h, comps,
                             params, model, law, dt)
        rows = _rows(f, t)
        acc = act.scatter_rows(acc, jnp.where(ok, i, N), rows)
        acc = act.scatter_rows(acc, jnp.where(ok, j, N), rows * sign)
        return acc, _put(h_flat, s, new)

    return act.chunked((acc, flat), count, size, n_chunks, compute)


__all__ = ["pair_law", "pair_contact_forces"]
