"""Linear spring-dashpot normal force ("linear"): a cheap contact model for exploration.

``F_n = k_n delta - c_n v_n`` with its own constants, the stiffness ``k_n`` (N/m) and
the coefficient of restitution ``e`` of a head-on impact. The dashpot is set from e by
the damped linear oscillator (:mod:`fibrejax.dem.oscillator`): for the effective mass
m* of the two fibres,

    c_n = 2 zeta sqrt(m* k_n),   zeta = -ln e / sqrt(pi^2 + ln^2 e),

so that a head-on impact, ``m* delta'' = -k_n delta - c_n delta'`` from delta = 0 at
speed v_0, returns to delta = 0 after the damped half period

    t_c = pi / omega_d,   omega_d = sqrt(k_n / m* - (c_n / (2 m*))^2) = omega_0 sqrt(1 - zeta^2),

with the speed e v_0, whatever v_0 (a force that turns attractive at the end of the
rebound, -c_n v_n at delta -> 0; ``normal_clamp`` removes that, and e rises). The
contact radius given to the tangential models is the geometric ``a = sqrt(R* delta)`` (as
Hertz's), so Mindlin's stiffness ``8 G* a`` and Thornton & Yin's law apply unchanged with
``mu F_n = mu k_n delta`` as the Coulomb limit; the tangential dashpot stays eq 2.8
(``beta_c``). Not the seed paper's law (that is "hertz").
"""
from __future__ import annotations

import math

import jax.numpy as jnp

from ..._pytree import pytree_dataclass
from ...lawparams import LawParams, constant
from ..oscillator import damping_ratio_from_restitution
from ..vectors import safe_sqrt
from .base import NormalLaw

STEPS_PER_CONTACT = 5.0
"""dt_crit of the law is the undamped half period of two single spheres over this
(:meth:`Linear.critical_time_step`)."""


@pytree_dataclass
class LinearParams(LawParams):
    """The constants of the linear spring-dashpot law."""

    k_n: jnp.ndarray = constant(1e5, "normal spring stiffness (1e5 N/m: about Hertz's "
                                "K_n of the paper's spheres at 1 m/s)", unit="N/m", low=1e-3)
    e: jnp.ndarray = constant(0.9, "coefficient of restitution of a head-on impact (sets the "
                              "normal dashpot)", low=1e-3, high=1.0)


def linear_damping_coefficient(m_eff, k_n, e):
    """c_n = 2 zeta sqrt(m* k_n) (kg/s), zeta = -ln e / sqrt(pi^2 + ln^2 e) (module docstring)."""
    return 2.0 * damping_ratio_from_restitution(e) * safe_sqrt(m_eff * k_n)


class Linear(NormalLaw):
    """Linear spring ``k_n delta`` with the dashpot of restitution ``e``
    (:func:`linear_damping_coefficient`)."""

    name = "linear"
    Params = LinearParams

    @staticmethod
    def elastic(law, delta, R_eff):
        k = law.normal_constants.k_n
        return k * delta, jnp.broadcast_to(k, jnp.shape(delta)), safe_sqrt(R_eff * delta)

    @staticmethod
    def damping(law, m_eff, K_n):
        return linear_damping_coefficient(m_eff, K_n, law.normal_constants.e)

    @staticmethod
    def critical_time_step(constants, params) -> float:
        """``pi sqrt(m_s / (2 k_n)) / 5``: the default step (0.4 of it) resolves the
        shortest undamped contact, two single spheres, with 12.5 steps (omega_0 dt = 0.25,
        far inside leapfrog's stability bound omega_0 dt < 2)."""
        m_s = float(params.sphere_mass)
        return math.pi * math.sqrt(0.5 * m_s / float(constants.k_n)) / STEPS_PER_CONTACT

    @staticmethod
    def contact_time(constants, params, speed: float) -> float:
        """The damped half period pi / omega_d of two equal single spheres (m* = m_s / 2),
        the same at every speed."""
        m = 0.5 * float(params.sphere_mass)
        k = float(constants.k_n)
        zeta = float(damping_ratio_from_restitution(float(constants.e)))
        return math.pi / (math.sqrt(k / m) * math.sqrt(1.0 - zeta ** 2))


__all__ = ["STEPS_PER_CONTACT", "LinearParams", "linear_damping_coefficient", "Linear"]
