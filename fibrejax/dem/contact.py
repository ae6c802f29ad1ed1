"""Sphere-sphere (and sphere-wall) contact forces: Hertz normal force, the damping
of eqs 2.7-2.8 of the seed paper (section 2.1), a tangential spring from the
registered tangential model (:mod:`fibrejax.dem.tangential`; Mindlin-Deresiewicz
with Thornton & Yin 1991 history by default) and the Coulomb cap of the total.

Conventions (all SI):

* ``n``: unit vector from the centre of sphere i toward its partner (the centre of
  sphere j, or the closest point of a wall).
* ``delta``: normal overlap (m); ``delta > 0`` is a contact, ``delta <= 0`` gives a
  zero force and an emptied history record.
* ``v_rel``: velocity of i's contact point minus the partner's contact point (m/s),
  ``(v_i + w_i x (r_i' n)) - (v_j + w_j x (-r_j' n))`` with ``r' = r - delta / 2``.
  The caller computes it, and the torques: on i ``r_i' n x F_i``, on j
  ``r_j' n x F_i`` (``F_i`` the force on i returned here).
* The tangential displacement increment of a step is ``v_t dt`` (leapfrog: the
  stored velocity times ``dt`` is exactly the displacement of the last step).

Identical materials are assumed (all fibres are made of one material):
``E* = E_c / (2 (1 - nu_c^2))`` and ``G* = G_c / (2 (2 - nu_c))``. The effective
radius is ``R* = r / 2`` for two equal spheres and ``R* = r`` for a sphere on a
flat wall of the same material (the wall's compliance is then counted in E*, G*
by the same formulas).

Everything is traced: no Python branching on array values, masks via
``jnp.where`` with safe inputs so that values and gradients stay finite at
``delta <= 0`` (where the force and its gradient are exactly zero).

:func:`contact_force` takes and returns [..., 3] arrays; the kernels of the DEM
call :func:`contact_force_components`, the same law on 3-vectors as (x, y, z)
tuples of arrays and a history record in component form (see
:mod:`fibrejax.dem.vectors` for why).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import vectors as vec
from .tangential import TANGENTIAL_MODELS, coulomb_cap, from_components, to_components
from .vectors import dot, safe_sqrt

_DAMPING_FACTOR = 2.0 * (5.0 / 6.0) ** 0.5  # the 2 sqrt(5/6) of eqs 2.7-2.8


def effective_moduli(params):
    """Effective contact moduli of two bodies of the same material (Pa).

    ``1/E* = 2 (1 - nu_c^2) / E_c`` and ``1/G* = 2 (2 - nu_c) / G_c`` with
    ``G_c = E_c / (2 (1 + nu_c))`` (Hertz 1882; Mindlin 1949; as used by
    Thornton & Yin 1991). ``params`` is a :class:`fibrejax.params.DEMParams`.

    Returns:
      (E_star, G_star).
    """
    nu = params.nu_c
    e_star = params.E_c / (2.0 * (1.0 - nu ** 2))
    g_star = params.G_c / (2.0 * (2.0 - nu))
    return e_star, g_star


def hertz_normal(delta, R_eff, E_eff):
    """Hertz (1882) elastic normal force, normal stiffness and contact radius.

    ``F_n = 4/3 E* sqrt(R*) delta^(3/2)``, ``a = sqrt(R* delta)``,
    ``K_n = dF_n/d delta = 2 E* a``. Valid for ``delta > 0`` (m); the caller
    masks ``delta <= 0``.

    Returns:
      (F_n (N), K_n (N/m), a (m)).
    """
    a = safe_sqrt(R_eff * delta)
    return 4.0 / 3.0 * E_eff * a * delta, 2.0 * E_eff * a, a


def damping_coefficient(m_eff, stiffness, beta_c):
    """Viscous coefficient ``2 sqrt(5/6) beta_c sqrt(m_f* K)`` (kg/s), eqs 2.7-2.8.

    ``m_f*`` is the effective mass of the two *fibres* (kg) and ``K`` the current
    normal (eq 2.7) or tangential (eq 2.8) stiffness dF/d delta (N/m). With the
    Hertz ``K_n = 2 E* a`` a head-on impact damped by eq 2.7 rebounds with exactly
    the restitution coefficient ``e`` of the seed paper's correlation
    ``beta_c = -ln e / sqrt(pi^2 + ln^2 e)`` (section 3), for every ``beta_c`` and
    impact speed: with the time variable ``ds = delta^(1/4) dt`` and
    ``z = delta^(5/4)`` the impact equation becomes a linear oscillator of damping
    ratio ``beta_c``. That holds for the force as written, which turns slightly
    attractive just before separation; clamping the net normal force at >= 0
    (``normal_clamp`` of :func:`contact_force`) raises e, e.g. 0.9506 instead of
    0.9501 at ``beta_c = 1.63e-2`` and 0.550 instead of 0.500 at ``beta_c = 0.2155``.
    """
    return _DAMPING_FACTOR * beta_c * safe_sqrt(m_eff * stiffness)


def contact_force(n, delta, v_rel, hist, R_eff, m_eff, E_eff, G_eff, mu, beta_c, dt,
                  model="thornton-yin", normal_clamp=False):
    """Total contact force on sphere i and the updated tangential history.

    Normal: Hertz ``F_n = 4/3 E* sqrt(R*) delta^(3/2)`` plus eq 2.7 damping
    ``F_dn = -2 sqrt(5/6) beta_c sqrt(m_f* K_n) v_n``, ``K_n = 2 E* a``. By default
    (``normal_clamp=False``) this is eq 2.7 as written: late in a damped rebound
    the dashpot outweighs the Hertz force and the net normal force is slightly
    attractive until the overlap returns to 0, which is what makes the paper's
    restitution correlation exact (:func:`damping_coefficient`). With
    ``normal_clamp=True`` (static) the net normal force is clamped at >= 0.
    Near separation the unclamped net force goes like delta^(1/4) v_n, whose
    derivative in delta is unbounded: at a fixed dt the restitution of a discrete
    impact is then a fine sawtooth in the moduli (amplitude ~1e-5 at dt = t_c/1000)
    and its gradient with respect to them is dominated by that sawtooth; the clamp
    removes it.

    Tangential: the spring force of ``model`` (static name registered in
    :data:`fibrejax.dem.tangential.TANGENTIAL_MODELS`: ``"thornton-yin"``,
    Mindlin-Deresiewicz with Thornton & Yin 1991 history, or ``"mindlin-coulomb"``,
    incremental no-slip stiffness ``8 G* a``), capped at ``mu F_n`` by the model.
    Eq 2.8 damping ``F_dt = -2 sqrt(5/6) beta_c sqrt(m_f* K_t) v_t`` uses the step's
    tangent stiffness K_t (zero while sliding). The total tangential force (spring
    plus damping) is limited to ``mu F_n`` in magnitude (elastic normal force, the
    same limit as the spring's), so damping never exceeds the Coulomb limit.

    Args:
      n: unit normal from i toward the partner, [..., 3].
      delta: overlap (m), [...]; ``<= 0`` gives zero force and an empty history.
      v_rel: contact-point velocity of i minus partner's, [..., 3] (m/s).
      hist: the slot's History of ``model`` (``TANGENTIAL_MODELS.get(model).History``),
        leading shape [...].
      R_eff: effective radius R* (m): r/2 for equal spheres, r for a wall.
      m_eff: effective mass of the two fibres m_f* (kg); the fibre mass for a wall.
      E_eff, G_eff: E* and G* (Pa), see :func:`effective_moduli`.
      mu: sliding friction coefficient; beta_c: contact damping coefficient.
      dt: DEM time step (s).
      model: tangential model name (static).
      normal_clamp: clamp the net normal force at >= 0 (static, default False).

    Returns:
      (force on i [..., 3] (N), new History of ``model``).
    """
    n = jnp.asarray(n)
    v_rel = jnp.asarray(v_rel, n.dtype)
    delta = jnp.asarray(delta, n.dtype)
    shape = jnp.broadcast_shapes(n.shape[:-1], v_rel.shape[:-1], delta.shape)
    n, v_rel = (jnp.broadcast_to(a, shape + (3,)) for a in (n, v_rel))
    f, new = contact_force_components(
        vec.split(n), jnp.broadcast_to(delta, shape), vec.split(v_rel), to_components(hist),
        R_eff, m_eff, E_eff, G_eff, mu, beta_c, dt, model, normal_clamp)
    return vec.join(f), from_components(new)


def contact_force_components(n, delta, v_rel, hist, R_eff, m_eff, E_eff, G_eff, mu, beta_c,
                             dt, model="thornton-yin", normal_clamp=False):
    """:func:`contact_force` on 3-vectors as (x, y, z) tuples of [...] arrays.

    ``n`` and ``v_rel`` are component tuples, ``hist`` a History in component form
    (:func:`fibrejax.dem.tangential.to_components`); returns (force on i as a
    component tuple, new History in component form). Same law, same units.
    """
    tangential = TANGENTIAL_MODELS.get(model)
    contact = delta > 0
    delta_s = jnp.where(contact, delta, 0.0)

    F_n, K_n, a = hertz_normal(delta_s, R_eff, E_eff)
    v_n = dot(v_rel, n)                      # > 0 when approaching
    v_t = vec.sub(v_rel, vec.scale(v_n, n))
    F_n, K_n, a, v_n, v_t = vec.materialize((F_n, K_n, a, v_n, v_t))
    spring, k_t, new_hist = tangential.update(hist, n, vec.scale(dt, v_t), a, F_n, mu, G_eff)
    spring, k_t, new_hist = vec.materialize((spring, k_t, new_hist))

    # normal: Hertz + eq 2.7 (attractive at the end of a damped rebound unless clamped)
    c_n = damping_coefficient(m_eff, K_n, beta_c)
    p = F_n + c_n * v_n
    if normal_clamp:
        p = jnp.maximum(p, 0.0)
    # tangential: spring + eq 2.8, total within the Coulomb limit
    c_t = damping_coefficient(m_eff, k_t, beta_c)
    f_t, _ = coulomb_cap(vec.sub(spring, vec.scale(c_t, v_t)), mu * F_n)
    force = vec.where(contact, vec.add(vec.scale(-p, n), f_t), 0.0)

    def keep_in_contact(leaf):
        return jnp.where(contact, leaf, jnp.zeros((), leaf.dtype))

    return force, jax.tree_util.tree_map(keep_in_contact, new_hist)


__all__ = ["effective_moduli", "hertz_normal", "damping_coefficient", "contact_force",
           "contact_force_components"]
