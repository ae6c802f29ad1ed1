"""The two clocks' step sizes: the gas step and the DEM sub-steps inside it (one rule).

The gas advances by dt_gas, the DEM by dt_gas / n_sub with the gas force held
(docs/coupling.md). The rule, used by the jobs (fibrejax.scene.gas.gas_dt_and_substeps),
the tests and the benchmarks alike:

1. dt_dem, the DEM step, from eq 3.1 and the Hertz/Rayleigh limit
   (:mod:`fibrejax.dem.timestep`; or the user's ``dem.dt``).
2. dt_gas_max (:func:`choose_gas_time_step`), the largest gas step allowed: the smaller of
   the gas solver's CFL/viscous limit and a fraction of the spheres' drag relaxation time.
3. :func:`two_clocks`: n_sub = floor(dt_gas_max / dt_dem) whole DEM steps per gas step,
   dt_gas = n_sub dt_dem. Both steps stay at or below their limits, the DEM steps at
   exactly dt_dem (the step the deposition took, the step ``dem.dt`` asked for) and no
   more of them than the gas limit needs (they are the costly clock: ~98 % of a coupled
   step at the paper's stiffness). Where dt_gas_max < dt_dem, one DEM step of dt_gas_max.

All host functions on concrete numbers, SI.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .. import defaults
from ..cfd.grid import Grid
from ..cfd.projection import VISCOUS_NUMBER, GasParams, gas_time_step
from .drag import DRAG_LAWS
from .mapping import EPS_MIN, sphere_volume

RELAXATION_FRACTION = 0.2
"""dt_gas <= this x tau_p (:func:`choose_gas_time_step`): a transient error of ~10 %."""


def _positive_seconds(name: str, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError, jax.errors.ConcretizationTypeError):
        x = math.nan
    if isinstance(v, bool) or not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0 (s), got {v!r}")
    return x


def two_clocks(dt_gas_max: float, dt_dem: float) -> tuple[float, int]:
    """(dt_gas, n_sub): n_sub = floor(dt_gas_max / dt_dem) >= 1 DEM steps of dt_dem per gas
    step of dt_gas = n_sub dt_dem (s, 1).

    dt_gas_max (s): the largest gas step allowed (:func:`choose_gas_time_step`, or a
    user's ``gas.dt``); dt_dem (s): the DEM step (fibrejax.dem.timestep.choose_time_step,
    eq 3.1 / Rayleigh). Then dt_gas <= dt_gas_max and the DEM step dt_gas / n_sub is
    dt_dem itself. A ratio within 1e-9 of an integer is taken as that integer
    (round-off). Where dt_gas_max < dt_dem the gas limit sets both: (dt_gas_max, 1).
    """
    hi, dt = _positive_seconds("dt_gas_max", dt_gas_max), _positive_seconds("dt_dem", dt_dem)
    ratio = hi / dt
    if ratio < 1.0 - 1e-9:
        return hi, 1
    n = max(1, int(math.floor(ratio + 1e-9 * ratio)))
    return n * dt, n


def drag_relaxation_time(radius, rho_s, gas_params: GasParams, drag: str = defaults.DRAG_LAW,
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
                         drag: str = defaults.DRAG_LAW, drag_params=None, eps=EPS_MIN,
                         cfl: float = defaults.GAS_CFL, viscous_number: float = VISCOUS_NUMBER,
                         relaxation_fraction: float = RELAXATION_FRACTION) -> float:
    """The largest gas step dt_gas_max (s): min(gas CFL/viscous limit, relaxation_fraction x tau_p).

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

    :func:`two_clocks` then makes it a whole number of DEM steps.
    Host function on concrete numbers; returns a Python float.
    """
    if not (isinstance(relaxation_fraction, (int, float)) and 0.0 < relaxation_fraction < 2.0):
        raise ValueError(f"relaxation_fraction must be in (0, 2), got {relaxation_fraction!r}")
    dt = float(gas_time_step(grid, gas_params, u_max, cfl=cfl, viscous_number=viscous_number))
    if radius is not None and rho_s is not None:
        tau = float(drag_relaxation_time(radius, rho_s, gas_params, drag, drag_params, eps, u_max))
        dt = min(dt, relaxation_fraction * tau)
    return dt


__all__ = ["two_clocks", "drag_relaxation_time", "choose_gas_time_step", "RELAXATION_FRACTION"]
