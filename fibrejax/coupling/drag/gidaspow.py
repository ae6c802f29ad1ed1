"""Ergun (1952) / Wen & Yu (1966) drag, the combination of Gidaspow (1994)."""
from __future__ import annotations

import jax.numpy as jnp

from ..._pytree import pytree_dataclass
from .base import DragLaw, LawParams, constant, particle_reynolds, safe_power, slip_speed


@pytree_dataclass
class GidaspowParams(LawParams):
    """Traced constants of the Ergun / Wen-Yu drag law (dimensionless).

    Defaults are Gidaspow's (1994) standard constants.
    """

    ergun_viscous: jnp.ndarray = constant(150.0, "viscous constant of Ergun's equation", low=0.0)
    ergun_inertial: jnp.ndarray = constant(1.75, "inertial constant of Ergun's equation", low=0.0)
    eps_switch: jnp.ndarray = constant(0.8, "porosity where Ergun gives way to Wen-Yu",
                                       low=0.0, high=1.0)
    wen_yu_exponent: jnp.ndarray = constant(2.65, "n of the Wen-Yu voidage factor eps^-n",
                                            low=0.0)
    schiller_a: jnp.ndarray = constant(0.15, "a of C_D = 24/Re (1 + a Re^p) below re_newton",
                                       low=0.0)
    schiller_p: jnp.ndarray = constant(0.687, "p of C_D = 24/Re (1 + a Re^p) below re_newton",
                                       low=0.0)
    re_newton: jnp.ndarray = constant(1000.0, "Re above which C_D = cd_newton", low=0.0)
    cd_newton: jnp.ndarray = constant(0.44, "Newton-regime drag coefficient", low=0.0)


def gidaspow_coefficient(params: GidaspowParams, slip, eps, diameter, rho_g, mu_g):
    """Per-sphere Ergun / Wen-Yu drag coefficient C_s (N s/m), F_drag = C_s (u_g - v_s).

    Gidaspow's interphase coefficient beta (force per unit bed volume per unit
    interstitial slip) is

      eps <  0.8 (Ergun):  beta = 150 (1-eps)^2 mu/(eps d^2) + 1.75 (1-eps) rho |s| / d
      eps >= 0.8 (Wen-Yu): beta = 3/4 C_D eps (1-eps) rho |s| / d * eps^-2.65,
                           C_D = 24/Re (1 + 0.15 Re^0.687) (Re < 1000), 0.44 above,
                           Re = eps rho d |s| / mu (eq 2.19),

    and it is the TOTAL drag on the spheres of that volume. With n = (1-eps)/V_s
    spheres per unit volume and eq 2.13's eps factor (each sphere feels
    eps C_s s), n eps C_s = beta, i.e. C_s = beta V_s / (eps (1-eps)):

      Ergun:  C_s = V_s/eps [150 (1-eps) mu/(eps d^2) + 1.75 rho |s| / d]
      Wen-Yu: C_s = (pi/8) d^2 rho (C_D |s|) eps^-2.65,
              C_D |s| = 24 mu/(eps rho d) (1 + 0.15 Re^0.687)  or  0.44 |s|.

    Both forms are regular at |s| = 0 and at eps -> 1 (at eps = 1 the Wen-Yu
    branch is the single-sphere Schiller-Naumann drag). Arguments as in
    :func:`fibrejax.coupling.drag.di_felice_coefficient`.
    """
    speed = slip_speed(slip)
    v_s = jnp.pi * diameter ** 3 / 6.0
    ergun = v_s / eps * (params.ergun_viscous * (1.0 - eps) * mu_g / (eps * diameter ** 2)
                         + params.ergun_inertial * rho_g * speed / diameter)
    re = particle_reynolds(slip, eps, diameter, rho_g, mu_g)
    cd_speed_stokes = 24.0 * mu_g / (eps * rho_g * diameter) * (
        1.0 + params.schiller_a * safe_power(re, params.schiller_p))
    cd_speed = jnp.where(re < params.re_newton, cd_speed_stokes, params.cd_newton * speed)
    wen_yu = (jnp.pi / 8.0) * diameter ** 2 * rho_g * cd_speed * eps ** (-params.wen_yu_exponent)
    return jnp.where(eps < params.eps_switch, ergun, wen_yu)


class Gidaspow(DragLaw):
    """Ergun for eps < eps_switch, Wen-Yu above (:func:`gidaspow_coefficient`)."""

    name = "gidaspow"
    Params = GidaspowParams
    coefficient = staticmethod(gidaspow_coefficient)


__all__ = ["GidaspowParams", "gidaspow_coefficient", "Gidaspow"]
