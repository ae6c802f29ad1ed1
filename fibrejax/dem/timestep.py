"""The DEM time step: the bond wave limit (eq 3.1) and the contact law's limit.

dt_crit = min(dt_bond, dt_contact); dt_contact is the normal contact law's
(:meth:`fibrejax.dem.normal.NormalLaw.critical_time_step`): the Rayleigh limit for
Hertz, the law of the constants ``params.normal_constants`` hold (None: Hertz). The default step is 0.4 dt_crit; a step
above 0.5 dt_crit is refused (the paper uses "a small fraction (<0.5)").
Optionally (an impact speed given) the step also resolves the law's contact time of
a head-on impact at that speed with a given number of steps, which the stability
limits do not: soft contacts hit fast last only a few of their steps
(:func:`hertz_contact_time`). These run on the host with concrete numbers.
"""
from __future__ import annotations

import math

from ..errors import ConfigError

DEFAULT_FRACTION = 0.4
MAX_FRACTION = 0.5


def bond_critical_time_step(bond_length: float, rho: float, E_b: float) -> float:
    """Eq 3.1: dt_cri = 0.8165 l_b sqrt(rho_f / E_b) (s), the time an axial wave needs
    to cross one bond (Guo et al. 2013)."""
    return 0.8165 * bond_length * math.sqrt(rho / E_b)


def rayleigh_time_step(radius: float, rho: float, E_c: float, nu_c: float) -> float:
    """Rayleigh-wave limit for Hertz contacts (s):
    dt_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu))."""
    G = E_c / (2.0 * (1.0 + nu_c))
    return math.pi * radius * math.sqrt(rho / G) / (0.1631 * nu_c + 0.8766)


def hertz_contact_time(radius: float, rho: float, E_c: float, nu_c: float,
                       speed: float) -> float:
    """Duration (s) of an elastic Hertz impact of two equal spheres at ``speed`` (m/s):
    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) with m* = m/2, R* = r/2 and
    E* = E_c / (2 (1 - nu_c^2)), the E* of the Hertz force 4/3 E* sqrt(R*) delta^(3/2)
    (Hertz 1882; Johnson, Contact Mechanics, 1985).
    A sphere on a wall of the same material lasts 2^(1/5) longer: the pair is the bound.
    The sphere's own mass is used, the shortest case (a sphere of a stiff fibre pushes with
    more of the fibre behind it)."""
    m = rho * 4.0 / 3.0 * math.pi * radius ** 3
    e_star = E_c / (2.0 * (1.0 - nu_c ** 2))
    return 2.868 * ((0.5 * m) ** 2 / (0.5 * radius * e_star ** 2 * speed)) ** 0.2


def critical_time_step(params, has_bonds: bool) -> float:
    """dt_crit = min(eq 3.1 if the fibres have bonds, the contact law's limit) (s): the
    Rayleigh limit for Hertz."""
    from .normal import law_of
    r, rho = float(params.radius), float(params.rho)
    constants = params.normal_constants
    dt = law_of(constants).critical_time_step(constants, params)
    if has_bonds:
        dt = min(dt, bond_critical_time_step(2.0 * r, rho, float(params.E_b)))
    return dt


def choose_time_step(params, has_bonds: bool, fraction: float | None = None,
                     dt: float | None = None, impact_speed: float = 0.0,
                     contact_steps: int = 20) -> float:
    """The DEM step: ``fraction`` x dt_crit (default 0.4), or an explicit ``dt``; with an
    ``impact_speed`` (m/s) > 0, at most t_c / ``contact_steps`` as well (t_c the contact
    law's contact time at that speed, for Hertz :func:`hertz_contact_time`), so that the
    fastest expected impacts last that many steps.

    Raises ConfigError if the step exceeds 0.5 dt_crit, naming the limit.
    """
    crit = critical_time_step(params, has_bonds)
    if dt is not None:
        if not dt > 0:
            raise ConfigError("dem.dt", f"must be > 0 s, got {dt}")
        if dt > MAX_FRACTION * crit * (1 + 1e-12):
            raise ConfigError(
                "dem.dt", f"{dt:.4g} s is above the stability limit: it must be <= "
                f"{MAX_FRACTION} x dt_crit = {MAX_FRACTION * crit:.4g} s "
                f"(dt_crit = {crit:.4g} s from eq 3.1 / the contact law)")
        return float(dt)
    if fraction is None:
        fraction = DEFAULT_FRACTION
    if not (0 < fraction <= MAX_FRACTION):
        raise ConfigError(
            "dem.dt_fraction", f"must be in (0, {MAX_FRACTION}] of the critical step "
            f"dt_crit = {crit:.4g} s, got {fraction}")
    if impact_speed < 0:
        raise ConfigError("dem.impact_speed", f"must be >= 0 m/s, got {impact_speed}")
    step = fraction * crit
    if impact_speed > 0:
        from .normal import law_of
        constants = params.normal_constants
        t_c = law_of(constants).contact_time(constants, params, impact_speed)
        step = min(step, t_c / contact_steps)
    return step
