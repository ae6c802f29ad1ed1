"""What every drag law shares: the coefficient form, its parameters, zero-slip helpers.

A drag law is written as a per-sphere coefficient C_s (N s/m) with

    F_drag = C_s (u_g - v_s)                                            (*)

where u_g is the interstitial gas velocity at the sphere, v_s the sphere
velocity and eps the local porosity. Eq 2.13 applies eps * F_drag to the
sphere, so the sphere feels eps C_s (u_g - v_s) and the gas, by the spreading
of :mod:`fibrejax.coupling.mapping`, the implicit drag coefficient

    beta_f = sum_s W_sf eps_s C_s / V_f                     (kg m^-3 s^-1).

Writing the laws as coefficients lets the gas solver treat drag implicitly.

Zero slip. C_D |u - v| is regular at |u - v| -> 0 although C_D diverges; each
law is written in the regular form, and every norm and fractional power of the
slip goes through a "double where" (value 0 and gradient 0 exactly at zero
slip; :func:`slip_speed`, :func:`sqrt_slip_speed`, :func:`safe_power`). The
force (*) then has value and Jacobian finite at zero slip (the Jacobian there
is the Stokes-like limit C_s(0) I).

A law is a :class:`DragLaw` subclass with a ``Params`` pytree of traced
constants (:mod:`fibrejax.lawparams`, shared with the contact laws). Every
constant is a field made by :func:`constant`, whose metadata
carries its unit, a one-line doc and its allowed closed range [low, high], so
a config layer can validate and document the constants of any registered law
(:func:`constants`).
"""
from __future__ import annotations

import jax.numpy as jnp

from ...lawparams import LawParams, concrete, constant, constants  # noqa: F401  (the laws' Params)


# ---------------------------------------------------------------------------
# slip helpers, regular at zero slip
# ---------------------------------------------------------------------------
def slip_speed(slip):
    """|u - v| (m/s) over the last axis; value and gradient 0 at zero slip.

    A plain ``jnp.linalg.norm`` has a NaN gradient at 0; here the square root
    only sees positive arguments ("double where").
    """
    q = jnp.sum(slip * slip, axis=-1)
    pos = q > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, q, 1.0)), 0.0)


def sqrt_slip_speed(slip):
    """|u - v|^(1/2) (m^1/2 s^-1/2); value and gradient 0 at zero slip."""
    q = jnp.sum(slip * slip, axis=-1)
    pos = q > 0
    return jnp.where(pos, jnp.where(pos, q, 1.0) ** 0.25, 0.0)


def safe_power(x, p):
    """x**p for x >= 0 with value and gradient 0 at x = 0 (p > 0)."""
    pos = x > 0
    return jnp.where(pos, jnp.where(pos, x, 1.0) ** p, 0.0)


def particle_reynolds(slip, eps, diameter, rho_g, mu_g):
    """Re = rho_g d_s eps |u_g - v_s| / mu_g, eq 2.19 (dimensionless)."""
    return rho_g * diameter * eps * slip_speed(slip) / mu_g


# ---------------------------------------------------------------------------
# the law interface and what follows from any law
# ---------------------------------------------------------------------------
class DragLaw:
    """A drag law: its ``Params`` pytree class and the coefficient C_s of (*).

    Subclasses set ``name``, ``Params`` (a pytree dataclass deriving from
    :class:`LawParams`, fields from :func:`constant`) and ``coefficient``.
    They are registered in ``fibrejax.coupling.drag.DRAG_LAWS``.
    """

    name: str = ""
    Params: type = None

    @staticmethod
    def coefficient(params, slip, eps, diameter, rho_g, mu_g):
        """C_s (N s/m), shape [...]: slip u_g - v_s [..., 3] (m/s), porosity eps [...],
        sphere diameter d_s (m), gas density rho_g (kg/m^3) and viscosity mu_g (Pa s)."""
        raise NotImplementedError

    @classmethod
    def default_params(cls):
        """The law's published constants (the field defaults)."""
        return cls.Params.create()


def drag_force(law, params, slip, eps, diameter, rho_g, mu_g):
    """F_drag = C_s (u_g - v_s) (N), eq 2.17 for Di Felice; shape [..., 3].

    This is F_drag itself; the sphere feels eps * F_drag (eq 2.13).
    """
    c = law.coefficient(params, slip, eps, diameter, rho_g, mu_g)
    return c[..., None] * slip


def uniform_bed_pressure_gradient(law, params, superficial_velocity, eps, diameter, rho_g,
                                  mu_g):
    """-dp/dy (Pa/m) of steady gas flow through a fixed uniform bed.

    Model-A gas momentum (docs/gas.md) at steady state with resting spheres:
    0 = -eps dp/dy - beta u, u = U/eps (interstitial), beta = n eps C_s and
    n = (1 - eps)/V_s spheres per unit volume. Hence

        -dp/dy = (1 - eps)/V_s * C_s(|u| = U/eps) * U / eps,

    which also equals the total gas force on the spheres per unit bed volume
    (buoyancy (1-eps)(-dp/dy) plus drag n eps C_s u). Used to compare drag laws
    with Ergun's equation and by coupled pressure-drop tests.
    """
    u = superficial_velocity / eps
    slip = jnp.stack([jnp.zeros_like(u), u, jnp.zeros_like(u)], axis=-1)
    c = law.coefficient(params, slip, eps, diameter, rho_g, mu_g)
    n = (1.0 - eps) / (jnp.pi * diameter ** 3 / 6.0)
    return n * c * u


__all__ = [
    "concrete", "slip_speed", "sqrt_slip_speed", "safe_power", "particle_reynolds", "constant",
    "constants", "LawParams", "DragLaw", "drag_force", "uniform_bed_pressure_gradient",
]
