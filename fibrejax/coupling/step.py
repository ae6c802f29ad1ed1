"""The coupled DEM-CFD step on two clocks (seed paper §2.3; docs/coupling.md).

One gas step of length dt_gas is one exchange between the phases:

    state at t_n: spheres x_n (velocities at the half step), gas (u, p)^n,
                  cell porosity eps_c^n, gas force F^n on every sphere
    1. DEM: n_sub sub-steps of dt_dem = dt_gas / n_sub with f_ext = F^n held
       constant (a lax.scan over fibrejax.dem.system.step, :func:`dem_substeps`)
       -> x_{n+1}, v
    2.-4. the exchange at x_{n+1} (:func:`fibrejax.coupling.exchange.gas_exchange`):
       mapping, implicit drag, gas step, F^{n+1} by eq 2.13 with the same weights,
       porosities, drag coefficients and sphere velocities, so momentum is
       exchanged to round-off.

The spheres then keep F^{n+1} for the next dt_gas. The lag is one gas step for
the particles (explicit), none for the gas (implicit drag), the usual CFD-DEM
splitting (Tsuji et al. 1993; Kafui et al. 2002). C_s is lagged too (evaluated
with u^n). Within the gas step the RK3 stages feel beta_f (u^k - vs_f) at their
own stage velocities, so the impulse the gas receives over [t_n, t_{n+1}] and
the one the spheres receive over the next step differ by O(dt_gas^2 du/dt): a
time-discretisation lag, not an inconsistency of the exchanged fields; at a
steady state nothing is lagged. The inlet y-face has v prescribed by the gas
solver; its share of the spread drag enters the inlet pressure GasState.p_in
(the gas solver's inlet half-cell balance), and the spheres feel the matching
gradient there (:func:`fibrejax.coupling.exchange.gas_pressure_gradient`).

A frozen bed (``CoupledSystem.frozen_bed``) runs no DEM at all: the spheres are
held at rest, and only the gas advances. A dry scene (``grid=None``) runs only
the DEM, without gas force. Everything a user may sweep or differentiate (drag
constants, U_in, rho_g, mu_g, E_b, ...) is a traced argument; the CoupledSystem
is static.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from ..cfd.projection import GasParams, GasState, initial_gas_state
from ..dem import system as dem
from .drag import DRAG_LAWS
from .exchange import (Exchange, gas_exchange, gas_force_with_coefficient, implicit_drag,
                       system_geometry)
from .mapping import check_cell_size
from .system import CoupledState, CoupledSystem


@pytree_dataclass
class CoupledAux:
    """What a coupled step reports besides the new state.

    Attributes:
      exchange: the gas exchange (:class:`fibrejax.coupling.exchange.Exchange`); None
        for a dry scene.
      dem: the DEM's :class:`fibrejax.dem.system.StepAux` averaged over the step's
        n_sub sub-steps (the time-mean wall forces over dt_gas, N); zero for a frozen bed.
    """

    exchange: Exchange | None
    dem: dem.StepAux


def dem_substeps(dem_state: dem.DEMState, dem_system: dem.DEMSystem, dem_params, dt_dem,
                 n_sub: int, f_ext=None) -> tuple[dem.DEMState, dem.StepAux]:
    """n_sub DEM steps of dt_dem (s) with the external (gas) force f_ext (N) held constant.

    Returns the state and the sub-steps' mean :class:`fibrejax.dem.system.StepAux`.
    """
    def one(carry, _):
        s, acc = carry
        s, aux = dem.step_with_aux(s, dem_system, dem_params, dt_dem, f_ext)
        return (s, jax.tree_util.tree_map(jnp.add, acc, aux)), None

    zero = dem.StepAux.zeros(dem_state.spheres.x.dtype)
    (out, total), _ = jax.lax.scan(one, (dem_state, zero), None, length=n_sub)
    return out, jax.tree_util.tree_map(lambda a: a / n_sub, total)


def init_coupled(dem_state: dem.DEMState, csys: CoupledSystem, dem_params, gas_params: GasParams,
                 drag_params=None, gas: GasState | None = None) -> CoupledState:
    """Initial coupled state: gas in plug flow v = U_in / eps_f (at rest if U_in = 0) with
    hydrostatic pressure (cfd.initial_gas_state, with the system's gas boundary
    conditions) unless ``gas`` is given, and the eq 2.13 force of that gas on the
    spheres (drag law ``csys.drag`` with ``drag_params``, default constants if None).

    Checks on the host: cells at least one sphere diameter, equal gravity in the
    DEM and gas parameters. A frozen bed starts (and stays) at rest.
    """
    x = dem_state.spheres.x
    zero_t = jnp.zeros((), x.dtype)
    if csys.dry:
        return CoupledState(dem=dem_state, gas=None, eps_c=None, gas_force=jnp.zeros_like(x),
                            time=zero_t)
    check_cell_size(csys.grid, dem_params.radius)
    try:
        g_dem, g_gas = np.asarray(dem_params.gravity, float), np.asarray(gas_params.gravity, float)
    except (TypeError, jax.errors.ConcretizationTypeError):
        g_dem = g_gas = None
    if g_dem is not None and not np.allclose(g_dem, g_gas, rtol=1e-12, atol=1e-300):
        raise ValueError(f"gas_params.gravity {g_gas} must equal dem_params.gravity {g_dem} "
                         "(m/s^2)")
    if csys.frozen_bed:
        dem_state = dem.at_rest(dem_state)
    if drag_params is None:
        drag_params = DRAG_LAWS.get(csys.drag).default_params()
    return _init_fields(dem_state, csys, dem_params, gas_params, drag_params, gas)


@functools.partial(jax.jit, static_argnames=("csys",))
def _init_fields(dem_state, csys, dem_params, gas_params, drag_params, gas):
    x = dem_state.spheres.x
    x_flat = x.reshape(-1, 3)
    v_flat = dem_state.spheres.v.reshape(-1, 3)
    radius = dem_params.radius
    bc = csys.gas_bc(gas_params)
    geom = system_geometry(csys, x_flat, radius)
    if gas is None:
        gas = initial_gas_state(csys.grid, gas_params, geom.eps_f, bc=bc)
    out = implicit_drag(gas, geom, v_flat, radius, gas_params, csys.grid, csys.drag, drag_params)
    force, _ = gas_force_with_coefficient(gas, geom.weights, out.eps, out.coefficient, v_flat,
                                          radius, gas_params, csys.grid, bc)
    return CoupledState(dem=dem_state, gas=gas, eps_c=geom.eps_c, gas_force=force.reshape(x.shape),
                        time=jnp.zeros((), x.dtype))


def coupled_step_with_aux(state: CoupledState, csys: CoupledSystem, dem_params,
                          gas_params: GasParams, drag_params, dt_gas,
                          geometry=None) -> tuple[CoupledState, CoupledAux]:
    """One gas step with its DEM sub-steps (module docstring); returns (state, CoupledAux).

    Args:
      state: :class:`CoupledState` at t_n.
      csys: :class:`CoupledSystem` (static).
      dem_params: DEMParams (traced); gas_params: GasParams (traced);
      drag_params: the drag law's parameter pytree (traced).
      dt_gas: gas time step (s), traced; dt_dem = dt_gas / csys.n_sub.
      geometry: precomputed :class:`BedGeometry` of the (frozen) spheres; only
        used when csys.frozen_bed (so a fixed bed can be mapped once per run).
    For a dry scene the exchange is None.
    """
    x_shape = state.dem.spheres.x.shape
    radius = dem_params.radius
    if csys.dry:
        new_dem, dem_aux = dem_substeps(state.dem, csys.dem, dem_params, dt_gas / csys.n_sub,
                                        csys.n_sub)
        return state.replace(dem=new_dem, time=state.time + dt_gas), CoupledAux(None, dem_aux)
    if csys.frozen_bed:
        new_dem = state.dem
        dem_aux = dem.StepAux.zeros(state.dem.spheres.x.dtype)
        x_flat = new_dem.spheres.x.reshape(-1, 3)
        v_flat = jnp.zeros_like(x_flat)
        geom = geometry if geometry is not None else system_geometry(csys, x_flat, radius)
    else:
        with jax.named_scope("dem"):
            new_dem, dem_aux = dem_substeps(state.dem, csys.dem, dem_params,
                                            dt_gas / csys.n_sub, csys.n_sub,
                                            f_ext=state.gas_force)
        x_flat = new_dem.spheres.x.reshape(-1, 3)
        v_flat = new_dem.spheres.v.reshape(-1, 3)
        with jax.named_scope("mapping"):
            geom = system_geometry(csys, x_flat, radius)
    with jax.named_scope("gas"):
        gas, ex = gas_exchange(state.gas, state.eps_c, geom, v_flat, radius, gas_params,
                               drag_params, dt_gas, csys)
    new = CoupledState(dem=new_dem, gas=gas, eps_c=geom.eps_c,
                       gas_force=ex.force.reshape(x_shape), time=state.time + dt_gas)
    return new, CoupledAux(ex, dem_aux)


def coupled_step(state: CoupledState, csys: CoupledSystem, dem_params, gas_params: GasParams,
                 drag_params, dt_gas) -> CoupledState:
    """One coupled step of dt_gas (see :func:`coupled_step_with_aux`)."""
    return coupled_step_with_aux(state, csys, dem_params, gas_params, drag_params, dt_gas)[0]


__all__ = ["CoupledAux", "dem_substeps", "init_coupled", "coupled_step", "coupled_step_with_aux"]
