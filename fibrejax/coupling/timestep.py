"""The two clocks' step sizes: DEM sub-steps per gas step and the gas step itself.

The gas advances by dt_gas, the DEM by dt_dem = dt_gas / n_sub with the gas force
held (docs/coupling.md). dt_dem comes from eq 3.1 and the Hertz/Rayleigh limit
(:mod:`fibrejax.dem.timestep`); dt_gas from the gas solver's CFL/viscous limit and
the particles' drag relaxation time. All host functions on concrete numbers, SI.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..cfd.grid import Grid
from ..cfd.projection import GasParams, gas_time_step
from .drag import DRAG_LAWS
from .mapping import EPS_MIN, sphere_volume


def choose_substeps(dt_gas: float, dt_dem: float) -> int:
    """Number of DEM sub-steps per gas step: n_sub = ceil(dt_gas / dt_dem).

    dt_dem (s) is the largest stable DEM step (fibrejax.dem.timestep.choose_time_step,
    eq 3.1 / Rayleigh); the actual DEM step dt_gas / n_sub is then <= dt_dem.
    A ratio within 1e-9 of an integer is taken as that integer (round-off).
    """
    vals = {}
    for name, v in (("dt_gas", dt_gas), ("dt_dem", dt_dem)):
        try:
            vals[name] = float(v)
        except (TypeError, ValueError, jax.errors.ConcretizationTypeError):
            vals[name] = math.nan
        if isinstance(v, bool) or not (math.isfinite(vals[name]) and vals[name] > 0):
            raise ValueError(f"{name} must be a finite number > 0 (s), got {v!r}")
    ratio = vals["dt_gas"] / vals["dt_dem"]
    n = max(1, math.ceil(ratio - 1e-9 * ratio))
    return int(n)


def drag_relaxation_time(radius, rho_s, gas_params: GasParams, drag: str = "di_felice",
                         drag_params=None, eps=EPS_MIN, slip_speed=0.0):
    """Particle drag relaxation time tau_p = m_s / (eps C_s) (s).

    The sphere's momentum equation with only drag, m_s dv/dt = eps C_s (u - v)
    (eq 2.13), relaxes the slip on this time. C_s is the drag law's coefficient
    at porosity ``eps`` and slip speed ``slip_speed`` (m/s); for Di Felice and
    Ergun eps C_s grows as eps falls and as the slip grows, so the default
    eps = EPS_MIN (the mapping's floor) and a slip of the largest expected gas
    speed give a lower bound of tau_p.
    """
    law = DRAG_LAWS.get(drag)
    p = law.default_params() if drag_params is None else drag_params
    dt = jnp.result_type(float)
    slip = jnp.array([0.0, 1.0, 0.0], dtype=dt) * jnp.asarray(slip_speed, dtype=dt)
    eps = jnp.asarray(eps, dtype=dt)
    c = law.coefficient(p, slip, eps, 2.0 * jnp.asarray(radius, dtype=dt), gas_params.rho_g, gas_params.mu_g)
    m_s = rho_s * sphere_volume(jnp.asarray(radius, dtype=dt))
    return m_s / (eps * c)


def choose_gas_time_step(grid: Grid, gas_params: GasParams, u_max: float, radius=None, rho_s=None,
                         drag: str = "di_felice", drag_params=None, eps=EPS_MIN, cfl: float = 0.5,
                         viscous_number: float = 0.5, relaxation_fraction: float = 0.2) -> float:
    """The gas step dt_gas (s): min(gas CFL/viscous limit, relaxation_fraction x tau_p).

    - Gas limit: cfd.gas_time_step(grid, gas_params, u_max, cfl, viscous_number),
      the stability of the explicit advection/viscous terms (drag and pressure are
      implicit in the gas and set no limit there).
    - Drag relaxation: the spheres hold F_gs constant over dt_gas, an explicit
      (forward Euler) treatment of m dv/dt = eps C_s (u - v): stable for
      dt_gas < 2 tau_p, with a relative error per step of about dt_gas / (2 tau_p)
      in transients (steady states such as a terminal velocity are exact). The
      default fraction 0.2 keeps that below 10 %. tau_p from
      :func:`drag_relaxation_time` at porosity ``eps`` (default the floor
      EPS_MIN, a lower bound) and slip u_max. Skipped if radius or rho_s is None.
    Host function on concrete numbers; returns a Python float.
    """
    if not (isinstance(relaxation_fraction, (int, float)) and 0.0 < relaxation_fraction < 2.0):
        raise ValueError(f"relaxation_fraction must be in (0, 2), got {relaxation_fraction!r}")
    dt = float(gas_time_step(grid, gas_params, u_max, cfl=cfl, viscous_number=viscous_number))
    if radius is not None and rho_s is not None:
        tau = float(drag_relaxation_time(radius, rho_s, gas_params, drag, drag_params, eps, u_max))
        dt = min(dt, relaxation_fraction * tau)
    return dt


__all__ = ["choose_substeps", "drag_relaxation_time", "choose_gas_time_step"]
