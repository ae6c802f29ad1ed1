"""Sphere-sphere (and sphere-wall) contact forces: the normal force of the registered
normal law (:mod:`fibrejax.dem.normal`; Hertz with the damping of eq 2.7 of the seed
paper, section 2.1, by default), a tangential spring from the registered tangential
model (:mod:`fibrejax.dem.tangential`; Mindlin-Deresiewicz with Thornton & Yin 1991
history by default) with the damping of eq 2.8, and the Coulomb cap of the total.

The law of a contact is one argument, a :class:`ContactLaw`: the two models (static,
resolved from their registries once, when the model is built) with the constants each
owns, and the shared materials E*, G*, mu, beta_c (traced). :func:`contact_law` makes
it from a :class:`fibrejax.dem.params.DEMModel` and :class:`fibrejax.dem.params.DEMParams`.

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

from typing import Any

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass, static
from . import vectors as vec
from .normal import damping_coefficient, hertz_normal, normal_law  # noqa: F401
from .tangential import coulomb_cap, from_components, tangential_model, to_components
from .vectors import dot


def effective_moduli(params):
    """Effective contact moduli of two bodies of the same material (Pa).

    ``1/E* = 2 (1 - nu_c^2) / E_c`` and ``1/G* = 2 (2 - nu_c) / G_c`` with
    ``G_c = E_c / (2 (1 + nu_c))`` (Hertz 1882; Mindlin 1949; as used by
    Thornton & Yin 1991). ``params`` is a :class:`fibrejax.dem.params.DEMParams`.

    Returns:
      (E_star, G_star).
    """
    nu = params.nu_c
    e_star = params.E_c / (2.0 * (1.0 - nu ** 2))
    g_star = params.G_c / (2.0 * (2.0 - nu))
    return e_star, g_star


def _own_constants(model, constants, what):
    """``constants`` (a model's Params, or None for its defaults), checked against ``model``."""
    if constants is None:
        return model.default_params()
    if not isinstance(constants, model.Params):
        raise TypeError(f"the {what} constants are {type(constants).__name__}, but the {what} "
                        f"model is {model.name!r}, whose constants are {model.Params.__name__}: "
                        f"give {model.Params.__name__}.create(...) or None (its defaults)")
    return constants


@pytree_dataclass
class ContactLaw:
    """The law of a contact: normal law, tangential model, their constants, the materials.

    Attributes:
      E_eff, G_eff: E* and G* (Pa), :func:`effective_moduli`.
      mu: sliding friction coefficient (``DEMParams.mu``, or ``mu_wall`` for a wall).
      beta_c: contact damping coefficient of eqs 2.7-2.8.
      normal_constants: the normal law's own constants (its ``Params`` pytree).
      tangential_constants: the tangential model's own constants (its ``Params``).
      normal: the :class:`fibrejax.dem.normal.NormalLaw` (static).
      tangential: the :class:`fibrejax.dem.tangential.TangentialModel` (static).
      normal_clamp: clamp the net normal force at >= 0 (static), see :func:`contact_force`.
    """

    E_eff: jnp.ndarray
    G_eff: jnp.ndarray
    mu: jnp.ndarray
    beta_c: jnp.ndarray
    normal_constants: Any
    tangential_constants: Any
    normal: type = static()
    tangential: type = static()
    normal_clamp: bool = static(default=False)

    @staticmethod
    def create(E_eff, G_eff, mu, beta_c, normal=None, tangential=None, normal_constants=None,
               tangential_constants=None, normal_clamp=False) -> "ContactLaw":
        """A law from its materials and models (registered names or classes; None: the
        registries' defaults) and their constants (None: the models' defaults)."""
        normal, tangential = normal_law(normal), tangential_model(tangential)
        return ContactLaw(
            E_eff=E_eff, G_eff=G_eff, mu=mu, beta_c=beta_c,
            normal_constants=_own_constants(normal, normal_constants, "normal"),
            tangential_constants=_own_constants(tangential, tangential_constants, "tangential"),
            normal=normal, tangential=tangential, normal_clamp=normal_clamp)


def law_constants(normal=None, tangential=None, normal_constants=(),
                  tangential_constants=()) -> dict:
    """The ``normal_constants`` and ``tangential_constants`` of
    :meth:`fibrejax.dem.params.DEMParams.create`: the ``Params`` of the normal law and of the
    tangential model (names or classes) with the given (name, value) pairs (a config's
    ``dem.normal_constants``, ``dem.tangential_constants``), the others at their defaults."""
    return dict(normal_constants=normal_law(normal).Params.create(**dict(normal_constants)),
                tangential_constants=tangential_model(tangential).Params.create(
                    **dict(tangential_constants)))


def with_laws(model):
    """``model`` (a DEMModel) with its normal law and tangential model as the registered
    classes (names looked up once; classes kept as they are)."""
    return model.replace(normal=normal_law(model.normal),
                         tangential=tangential_model(model.tangential))


def contact_law(model, params, wall: bool = False) -> ContactLaw:
    """The :class:`ContactLaw` of ``model`` (a DEMModel: its normal law, tangential model and
    clamp) with the materials and law constants of ``params`` (a DEMParams): friction
    ``params.mu`` between spheres, ``params.mu_wall`` against a wall (``wall=True``)."""
    E_star, G_star = effective_moduli(params)
    return ContactLaw.create(E_star, G_star, params.mu_wall if wall else params.mu,
                             params.beta_c, model.normal, model.tangential,
                             params.normal_constants, params.tangential_constants,
                             model.normal_clamp)


def contact_force(law: ContactLaw, n, delta, v_rel, hist, R_eff, m_eff, dt):
    """Total contact force on sphere i and the updated tangential history.

    Normal: the elastic force of ``law.normal`` plus its dashpot ``-c_n v_n``; for
    Hertz (the default) ``F_n = 4/3 E* sqrt(R*) delta^(3/2)`` and eq 2.7,
    ``c_n = 2 sqrt(5/6) beta_c sqrt(m_f* K_n)``, ``K_n = 2 E* a``. By default
    (``law.normal_clamp`` False) this is eq 2.7 as written: late in a damped rebound
    the dashpot outweighs the elastic force and the net normal force is slightly
    attractive until the overlap returns to 0, which is what makes the paper's
    restitution correlation exact (:func:`fibrejax.dem.normal.hertz.damping_coefficient`).
    With ``normal_clamp`` the net normal force is clamped at >= 0.
    Near separation the unclamped Hertz net force goes like delta^(1/4) v_n, whose
    derivative in delta is unbounded: at a fixed dt the restitution of a discrete
    impact is then a fine sawtooth in the moduli (amplitude ~1e-5 at dt = t_c/1000)
    and its gradient with respect to them is dominated by that sawtooth; the clamp
    removes it.

    Tangential: the spring force of ``law.tangential`` (Mindlin-Deresiewicz with
    Thornton & Yin 1991 history, or the incremental no-slip stiffness ``8 G* a``),
    capped at ``mu F_n`` by the model. Eq 2.8 damping
    ``F_dt = -2 sqrt(5/6) beta_c sqrt(m_f* K_t) v_t`` uses the step's tangent stiffness
    K_t (zero while sliding). The total tangential force (spring plus damping) is
    limited to ``mu F_n`` in magnitude (elastic normal force, the same limit as the
    spring's), so damping never exceeds the Coulomb limit.

    Args:
      law: the :class:`ContactLaw` (:func:`contact_law`, or ContactLaw.create).
      n: unit normal from i toward the partner, [..., 3].
      delta: overlap (m), [...]; ``<= 0`` gives zero force and an empty history.
      v_rel: contact-point velocity of i minus partner's, [..., 3] (m/s).
      hist: the slot's History of ``law.tangential``, leading shape [...].
      R_eff: effective radius R* (m): r/2 for equal spheres, r for a wall.
      m_eff: effective mass of the two fibres m_f* (kg); the fibre mass for a wall.
      dt: DEM time step (s).

    Returns:
      (force on i [..., 3] (N), new History of ``law.tangential``).
    """
    n = jnp.asarray(n)
    v_rel = jnp.asarray(v_rel, n.dtype)
    delta = jnp.asarray(delta, n.dtype)
    shape = jnp.broadcast_shapes(n.shape[:-1], v_rel.shape[:-1], delta.shape)
    n, v_rel = (jnp.broadcast_to(a, shape + (3,)) for a in (n, v_rel))
    f, new = contact_force_components(
        law, vec.split(n), jnp.broadcast_to(delta, shape), vec.split(v_rel),
        to_components(hist), R_eff, m_eff, dt)
    return vec.join(f), from_components(new)


def contact_force_components(law: ContactLaw, n, delta, v_rel, hist, R_eff, m_eff, dt):
    """:func:`contact_force` on 3-vectors as (x, y, z) tuples of [...] arrays.

    ``n`` and ``v_rel`` are component tuples, ``hist`` a History in component form
    (:func:`fibrejax.dem.tangential.to_components`); returns (force on i as a
    component tuple, new History in component form). Same law, same units.
    """
    contact = delta > 0
    delta_s = jnp.where(contact, delta, 0.0)

    F_n, K_n, a = law.normal.elastic(law, delta_s, R_eff)
    v_n = dot(v_rel, n)                      # > 0 when approaching
    v_t = vec.sub(v_rel, vec.scale(v_n, n))
    F_n, K_n, a, v_n, v_t = vec.materialize((F_n, K_n, a, v_n, v_t))
    spring, k_t, new_hist = law.tangential.update(law, hist, n, vec.scale(dt, v_t), a, F_n)
    spring, k_t, new_hist = vec.materialize((spring, k_t, new_hist))

    # normal: elastic + dashpot (eq 2.7 for Hertz; attractive at the end of a damped
    # rebound unless clamped)
    c_n = law.normal.damping(law, m_eff, K_n)
    p = F_n + c_n * v_n
    if law.normal_clamp:
        p = jnp.maximum(p, 0.0)
    # tangential: spring + eq 2.8, total within the Coulomb limit
    c_t = damping_coefficient(m_eff, k_t, law.beta_c)
    f_t, _ = coulomb_cap(vec.sub(spring, vec.scale(c_t, v_t)), law.mu * F_n)
    force = vec.where(contact, vec.add(vec.scale(-p, n), f_t), 0.0)

    def keep_in_contact(leaf):
        return jnp.where(contact, leaf, jnp.zeros((), leaf.dtype))

    return force, jax.tree_util.tree_map(keep_in_contact, new_hist)


__all__ = ["effective_moduli", "hertz_normal", "damping_coefficient", "ContactLaw",
           "law_constants", "with_laws", "contact_law", "contact_force", "contact_force_components"]
