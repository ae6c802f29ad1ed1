"""Incremental no-slip Mindlin tangential spring with a Coulomb cap ("mindlin-coulomb").

The simpler alternative to Thornton & Yin: the stiffness of the Mindlin (1949)
no-slip solution, 8 G* a, for every increment, and gross sliding at mu F_n.
It carries only the spring force and the contact flag.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..._pytree import pytree_dataclass
from ...lawparams import LawParams
from .. import vectors as vec
from .base import TangentialModel, carry_to_tangent_plane, code, coulomb_cap, vector

MODE_CONTACT = 1  # the ``mode`` of a live record


@pytree_dataclass
class MindlinCoulombHistory:
    """Memory of a "mindlin-coulomb" contact slot (leading shape [...]).

    Attributes:
      ft: tangential spring force on sphere i, [..., 3] (N), in the tangent plane.
      mode: 0 no contact, 1 in contact, [...] int32.
    """

    ft: jnp.ndarray = vector("tangential spring force on sphere i (N)")
    mode: jnp.ndarray = code("0 no contact, 1 in contact")


def mindlin_coulomb_update(t_vec, ddelta, a, muN, G_eff):
    """Incremental no-slip Mindlin tangential spring with a Coulomb cap.

    ``T <- T + 8 G* a ddelta``, then ``|T| <= mu F_n`` (gross sliding). ``t_vec`` is
    the spring force aligned with the tangential displacement (N), ``ddelta`` the
    displacement increment v_t dt (m), both (x, y, z) tuples; ``a`` the contact
    radius (m).

    Returns:
      (new t_vec, tangent stiffness K_t (N/m): 8 G* a sticking, 0 sliding).
    """
    k0 = 8.0 * G_eff * a
    t_new, sliding = coulomb_cap(vec.add(t_vec, vec.scale(k0, ddelta)), muN)
    return t_new, jnp.where(sliding, 0.0, k0)


@pytree_dataclass
class MindlinCoulombParams(LawParams):
    """No constants of its own: mu and G* are the materials of DEMParams."""


class MindlinCoulomb(TangentialModel):
    """No-slip Mindlin stiffness 8 G* a with a Coulomb cap (:func:`mindlin_coulomb_update`)."""

    name = "mindlin-coulomb"
    Params = MindlinCoulombParams
    History = MindlinCoulombHistory

    @staticmethod
    def update(law, hist, n, ddelta, a, F_n):
        mu, G_eff = law.mu, law.G_eff
        # the spring force aligned with the displacement is -ft (ft acts on i)
        t_vec = vec.neg(carry_to_tangent_plane(hist.ft, n))
        t_new, k_t = mindlin_coulomb_update(t_vec, ddelta, a, mu * F_n, G_eff)
        new = MindlinCoulombHistory(ft=vec.neg(t_new),
                                    mode=jnp.full(F_n.shape, MODE_CONTACT, jnp.int32))
        return vec.neg(t_new), k_t, new


__all__ = ["MindlinCoulombParams", "MODE_CONTACT", "MindlinCoulombHistory", "mindlin_coulomb_update", "MindlinCoulomb"]
