"""Di Felice (1994) drag, the seed paper's eqs 2.17-2.20, and a sphere's terminal velocity.

The coefficient C_s behaves like C_s(0) + O(|slip|^{1/2}) at small slip; its
slip-gradient, which is unbounded as |slip| -> 0, is reported as 0 exactly at
|slip| = 0 (C_s is an even function of the slip, so 0 is the symmetric
choice). Re is floored at :data:`RE_FLOOR` only inside log10 (eq 2.20).
"""
from __future__ import annotations

import jax.numpy as jnp

from ..._pytree import pytree_dataclass
from .base import DragLaw, LawParams, concrete, constant, particle_reynolds, sqrt_slip_speed

RE_FLOOR = 1e-30
"""Floor applied to Re only inside log10 of eq 2.20 (chi is then chi0 to round-off)."""


@pytree_dataclass
class DiFeliceParams(LawParams):
    """Traced constants of the Di Felice law (dimensionless).

    C_D = (c0 + c1 / sqrt(Re))^2                                   (eq 2.18)
    chi = chi0 - chi1 exp(-(chi_center - log10 Re)^2 / 2)         (eq 2.20)

    Defaults are the seed paper's (Di Felice 1994) values.
    """

    c0: jnp.ndarray = constant(0.63, "inertial term of C_D (eq 2.18)", low=0.0)
    c1: jnp.ndarray = constant(4.8, "viscous term of C_D, times Re^-1/2 (eq 2.18)", low=0.0)
    chi0: jnp.ndarray = constant(3.7, "voidage exponent far from the dip (eq 2.20); at most "
                                 "10, well above any measured bed's (Di Felice: 3.05-3.7; "
                                 "Richardson-Zaki n + 1: 3.4-5.7): eps^-chi0 of a packed bed "
                                 "is then below 1e4, where chi0 = 200 gave 1e80",
                                 low=0.0, high=10.0)
    chi1: jnp.ndarray = constant(0.65, "depth of the voidage-exponent dip (eq 2.20)")
    chi_center: jnp.ndarray = constant(1.5, "log10 Re of the dip's centre (eq 2.20)")


def di_felice_chi(params: DiFeliceParams, reynolds):
    """Voidage exponent chi(Re) of eq 2.20; Re floored at RE_FLOOR inside log10 only."""
    log_re = jnp.log10(jnp.maximum(reynolds, RE_FLOOR))
    return params.chi0 - params.chi1 * jnp.exp(-0.5 * (params.chi_center - log_re) ** 2)


def di_felice_coefficient(params: DiFeliceParams, slip, eps, diameter, rho_g, mu_g):
    """Per-sphere Di Felice drag coefficient C_s (N s/m), F_drag = C_s (u_g - v_s).

    From eq 2.17, F_drag = 1/2 C_D rho_g (pi d^2/4) eps^2 |s| s eps^-(chi+1) with
    s = u_g - v_s, so C_s = (pi/8) rho_g d^2 eps^(1-chi) (C_D |s|). With eq 2.18 and
    Re = rho_g d eps |s| / mu_g (eq 2.19), |s|/Re = mu_g / (rho_g d eps) and

        C_D |s| = (c0 sqrt|s| + c1 sqrt(mu_g / (rho_g d eps)))^2,

    which is regular at |s| = 0 (the Stokes-like limit C_s -> (pi/8) c1^2 mu_g d
    eps^-chi0). chi(Re) is eq 2.20.

    Args:
      params: :class:`DiFeliceParams`.
      slip: u_g - v_s (m/s), shape [..., 3].
      eps: local porosity at the sphere, shape [...] (or broadcastable).
      diameter: sphere diameter d_s (m).
      rho_g, mu_g: gas density (kg/m^3) and shear viscosity (Pa s).
    Returns:
      C_s, shape [...] (N s/m).
    """
    re = particle_reynolds(slip, eps, diameter, rho_g, mu_g)
    chi = di_felice_chi(params, re)
    root = params.c0 * sqrt_slip_speed(slip) + params.c1 * jnp.sqrt(mu_g / (rho_g * diameter * eps))
    return (jnp.pi / 8.0) * rho_g * diameter ** 2 * eps ** (1.0 - chi) * root ** 2


class DiFelice(DragLaw):
    """Di Felice (1994), eqs 2.17-2.20 (:func:`di_felice_coefficient`)."""

    name = "di_felice"
    Params = DiFeliceParams
    coefficient = staticmethod(di_felice_coefficient)


def terminal_velocity(d, rho_s, rho_g, mu_g, g, params: DiFeliceParams | None = None):
    """Terminal settling speed (m/s) of one sphere in unbounded gas (Di Felice, eps = 1).

    Balance of weight minus buoyancy with the drag of eq 2.17 at eps = 1:

        V_s (rho_s - rho_g) g = (pi/8) rho_g d^2 (C_D U) U,   C_D U^2 = (c0 U + c1 sqrt(nu U/d))^2

    (nu = mu_g/rho_g). Taking square roots, x = sqrt(U) solves
    c0 x^2 + c1 sqrt(nu/d) x - R = 0 with R = sqrt(8 V_s (rho_s - rho_g) g /
    (pi rho_g d^2)) = sqrt(4 (rho_s - rho_g) g d / (3 rho_g)), so

        sqrt(U) = (-b + sqrt(b^2 + 4 c0 R)) / (2 c0),   b = c1 sqrt(nu/d).

    Args: d sphere diameter (m), rho_s, rho_g densities (kg/m^3), mu_g viscosity
    (Pa s), g magnitude of gravity (m/s^2), params the Di Felice constants.
    """
    for name, val in (("d", d), ("mu_g", mu_g), ("rho_g", rho_g), ("g", g)):
        x = concrete(val)
        if x is not None and not x > 0:
            raise ValueError(f"terminal_velocity: {name} must be > 0, got {x}")
    rs, rg = concrete(rho_s), concrete(rho_g)
    if rs is not None and rg is not None and not rs > rg:
        raise ValueError(f"terminal_velocity: rho_s must be > rho_g for settling, "
                         f"got rho_s={rs}, rho_g={rg}")
    p = DiFeliceParams.create() if params is None else params
    r = jnp.sqrt(4.0 * (rho_s - rho_g) * g * d / (3.0 * rho_g))
    b = p.c1 * jnp.sqrt(mu_g / (rho_g * d))
    x = (-b + jnp.sqrt(b * b + 4.0 * p.c0 * r)) / (2.0 * p.c0)
    return x * x


__all__ = ["RE_FLOOR", "DiFeliceParams", "di_felice_chi", "di_felice_coefficient", "DiFelice",
           "terminal_velocity"]
