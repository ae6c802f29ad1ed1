"""The damped linear oscillator m x'' + c x' + k x = 0: restitution and damping ratio.

With the damping ratio ``zeta = c / (2 sqrt(m k))`` (0 <= zeta < 1) and the natural
frequency ``omega_0 = sqrt(k / m)``, a contact that starts at x = 0 with speed v_0
follows ``x(t) = v_0 / omega_d exp(-zeta omega_0 t) sin(omega_d t)``,
``omega_d = omega_0 sqrt(1 - zeta^2)``; it returns to x = 0 after the half period
``pi / omega_d`` with the speed ``e v_0``, ``e = exp(-pi zeta / sqrt(1 - zeta^2))``,
i.e. ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``. Used by the linear spring-dashpot contact
(:mod:`fibrejax.dem.normal.linear`) and the bonds' damping (eqs 2.9-2.12, seed paper
section 3). Traced (jax.numpy), SI units.
"""
from __future__ import annotations

import jax.numpy as jnp


def damping_ratio_from_restitution(e):
    """zeta = -ln e / sqrt(pi^2 + ln^2 e) for a restitution 0 < e <= 1 (e = 1: zeta = 0)."""
    ln_e = jnp.log(e)
    return -ln_e / jnp.sqrt(jnp.pi ** 2 + ln_e ** 2)


def restitution_from_damping_ratio(zeta):
    """e = exp(-pi zeta / sqrt(1 - zeta^2)) for an underdamped oscillator, 0 <= zeta < 1."""
    return jnp.exp(-jnp.pi * zeta / jnp.sqrt(1.0 - zeta ** 2))


__all__ = ["damping_ratio_from_restitution", "restitution_from_damping_ratio"]
