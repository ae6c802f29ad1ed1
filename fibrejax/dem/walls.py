"""Sphere-wall contacts with the flat walls y = 0 (bottom) and y = Ly (top).

A wall is treated as a sphere of infinite radius and infinite mass made of the
fibres' material: the same Hertz / tangential-model law of
:func:`fibrejax.dem.contact.contact_force` with ``R* = r`` (the sphere radius),
``E*``, ``G*`` from :func:`~fibrejax.dem.contact.effective_moduli` (identical
materials), ``m_f*`` = the mass of the sphere's fibre, the wall friction
coefficient ``params.mu_wall`` and the contact damping ``params.beta_c``
(eqs 2.7-2.8). Walls are at rest. The contact point lies at ``r - delta/2``
from the sphere centre along the normal (both bodies deform alike), which is the
lever arm of the wall's tangential force. SI units.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .contact import contact_force, effective_moduli
from .tangential import empty_history

BOTTOM, TOP = 0, 1  # slot index of each wall in the history's second axis


def empty_wall_history(n_spheres, model="thornton-yin", dtype=None):
    """All-empty wall contact history of the tangential ``model``, leading shape
    [n_spheres, 2] (bottom, top)."""
    if int(n_spheres) < 0:
        raise ValueError(f"n_spheres must be >= 0, got {n_spheres}")
    return empty_history(model, (int(n_spheres), 2), dtype)


def wall_overlaps(y, radius, Ly):
    """Overlaps (m) with the bottom wall y = 0 and the top wall y = Ly, [N, 2].

    ``delta_bottom = r - y`` and ``delta_top = y + r - Ly``; positive in contact.
    """
    return jnp.stack([radius - y, y + radius - Ly], axis=-1)


def wall_forces(x, v, w, radius, fibre_mass, wall_hist, params, Ly, top_wall: bool,
                dt, model="thornton-yin", normal_clamp=False):
    """Contact forces and moments of each wall on every sphere.

    Args:
      x, v, w: positions (m), velocities (m/s), angular velocities (rad/s), flat [N, 3].
      radius: sphere radius r (m), scalar or [N].
      fibre_mass: mass of each sphere's fibre (kg), scalar or [N] (the m_f* of
        eqs 2.7-2.8 against an immovable wall).
      wall_hist: History of the tangential ``model`` with leading shape [N, 2]
        (slot 0 the bottom wall, slot 1 the top wall), :func:`empty_wall_history`.
      params: :class:`fibrejax.params.DEMParams` (E_c, nu_c, mu_wall, beta_c used).
      Ly: height of the top wall (m).
      top_wall: static; when False only the bottom wall acts (the top slot stays
        empty and costs nothing).
      dt: DEM time step (s).
      model: tangential model name (static), fibrejax.dem.tangential.TANGENTIAL_MODELS.
      normal_clamp: clamp the net normal force at >= 0 (static), see contact_force.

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
    n_walls = 2 if top_wall else 1
    dtype = x.dtype

    r = jnp.broadcast_to(jnp.asarray(radius, dtype), (n_sph,))
    m_f = jnp.broadcast_to(jnp.asarray(fibre_mass, dtype), (n_sph,))
    e_star, g_star = effective_moduli(params)

    delta = wall_overlaps(x[:, 1], r, Ly)[:, :n_walls]           # [N, W]
    normals = jnp.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]], dtype)[:n_walls]
    n = jnp.broadcast_to(normals, (n_sph, n_walls, 3))
    lever = (r[:, None] - 0.5 * delta)[..., None] * n                      # centre -> contact point
    v_rel = v[:, None, :] + jnp.cross(w[:, None, :], lever)              # wall at rest

    hist = jax.tree.map(lambda h: h[:, :n_walls], wall_hist)
    f, new_hist = contact_force(n, delta, v_rel, hist, r[:, None], m_f[:, None],
                                e_star, g_star, params.mu_wall, params.beta_c, dt, model,
                                normal_clamp)
    torque = jnp.cross(lever, f)
    if not top_wall:   # the top column is zero, and its history slot stays empty
        pad = lambda h: jnp.concatenate([h, jnp.zeros_like(h)], axis=1)
        f, torque = pad(f), pad(torque)
        new_hist = jax.tree.map(pad, new_hist)
    return f, torque, new_hist
