"""Hertz (1882) elastic normal force with the damping of eq 2.7 ("hertz", the seed paper's law).

``F_n = 4/3 E* sqrt(R*) delta^(3/2)`` and ``F_dn = -2 sqrt(5/6) beta_c sqrt(m_f* K_n) v_n``,
``K_n = 2 E* a`` (section 2.1). Its constants are the shared materials E_c, nu_c (through
E*) and beta_c of :class:`fibrejax.dem.params.DEMParams`, so its ``Params`` is empty.
"""
from __future__ import annotations

from ..._pytree import pytree_dataclass
from ...lawparams import LawParams
from ..vectors import safe_sqrt
from .base import NormalLaw

_DAMPING_FACTOR = 2.0 * (5.0 / 6.0) ** 0.5  # the 2 sqrt(5/6) of eqs 2.7-2.8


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
    (``normal_clamp`` of :func:`fibrejax.dem.contact.contact_force`) raises e, e.g.
    0.9506 instead of 0.9501 at ``beta_c = 1.63e-2`` and 0.550 instead of 0.500 at
    ``beta_c = 0.2155``.
    """
    return _DAMPING_FACTOR * beta_c * safe_sqrt(m_eff * stiffness)


@pytree_dataclass
class HertzParams(LawParams):
    """No constants of its own: E*, beta_c are the materials of DEMParams."""


class Hertz(NormalLaw):
    """Hertz elastic force (:func:`hertz_normal`) with the eq 2.7 dashpot
    (:func:`damping_coefficient`)."""

    name = "hertz"
    Params = HertzParams

    @staticmethod
    def elastic(law, delta, R_eff):
        return hertz_normal(delta, R_eff, law.E_eff)

    @staticmethod
    def damping(law, m_eff, K_n):
        return damping_coefficient(m_eff, K_n, law.beta_c)

    @staticmethod
    def critical_time_step(constants, params) -> float:
        """The Rayleigh-wave limit of the spheres' material
        (:func:`fibrejax.dem.timestep.rayleigh_time_step`)."""
        from ..timestep import rayleigh_time_step
        return rayleigh_time_step(float(params.radius), float(params.rho), float(params.E_c),
                                  float(params.nu_c))

    @staticmethod
    def contact_time(constants, params, speed: float) -> float:
        """The elastic Hertz impact's duration (:func:`fibrejax.dem.timestep.hertz_contact_time`)."""
        from ..timestep import hertz_contact_time
        return hertz_contact_time(float(params.radius), float(params.rho), float(params.E_c),
                                  float(params.nu_c), speed)


__all__ = ["hertz_normal", "damping_coefficient", "HertzParams", "Hertz"]
